# All four CCFDM ablations (no_curiosity, no_fdm, similarity, batch_size) and plain ccfdm, once each.
defaults:
  - _common
  - _self_
sweep:
  name: all_ablations
  methods: [ccfdm, ccfdm+no_curiosity, ccfdm+no_fdm, ccfdm+similarity_bilinear, ccfdm+similarity_dot,
            ccfdm+batch_size_128, ccfdm+batch_size_256, ccfdm+batch_size_512]
