# Ablation: CCFDM without the forward dynamics model, hence without the curiosity computed from its error
# (CURL's contrast of q with the key of the same observation; docs/presets.md), vs plain ccfdm (shared with
# paper_grid).
defaults:
  - _common
  - _self_
sweep:
  name: no_fdm
  methods: [ccfdm, ccfdm+no_fdm]
