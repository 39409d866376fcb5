# Ablation: the contrastive similarity, bilinear (q^T W k) vs dot product (q^T k). Whichever is
# ccfdm's default is the plain ccfdm run (shared with paper_grid).
defaults:
  - _common
  - _self_
sweep:
  name: similarity
  methods: [ccfdm+similarity_bilinear, ccfdm+similarity_dot]
