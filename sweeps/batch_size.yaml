# Ablation: batch size 128 / 256 / 512. The one equal to ccfdm's default is the plain ccfdm run
# (shared with paper_grid).
defaults:
  - _common
  - _self_
sweep:
  name: batch_size
  methods: [ccfdm+batch_size_128, ccfdm+batch_size_256, ccfdm+batch_size_512]
