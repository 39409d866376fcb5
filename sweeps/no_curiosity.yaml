# Ablation: CCFDM without the curiosity (intrinsic) reward, vs plain ccfdm (shared with paper_grid).
defaults:
  - _common
  - _self_
sweep:
  name: no_curiosity
  methods: [ccfdm, ccfdm+no_curiosity]
