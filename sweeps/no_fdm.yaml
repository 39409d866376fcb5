# Ablation: CCFDM without the forward dynamics model (CURL-like contrast of q with the key of the
# same observation), vs plain ccfdm (shared with paper_grid).
defaults:
  - _common
  - _self_
sweep:
  name: no_fdm
  methods: [ccfdm, ccfdm+no_fdm]
