# Ablation: CCFDM without the forward dynamics model, hence without the curiosity computed from its error
# (CURL's contrast of q with the key of the same observation; docs/presets.md), vs plain ccfdm (shared with
# paper_grid) and vs ccfdm+no_curiosity, from which it differs in the forward model alone (the claims ledger's
# FDM row; its cells are shared with the no_curiosity sweep).
defaults:
  - _common
  - _self_
sweep:
  name: no_fdm
  methods: [ccfdm, ccfdm+no_curiosity, ccfdm+no_fdm]
