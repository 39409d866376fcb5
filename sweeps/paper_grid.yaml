# Table 1: six tasks x the paper's methods x five seeds at 500k env steps (evaluations at 100k and 500k included):
# 30 runs per method.  python -m sweeps.launch paper_grid   (or: make reproduce)
# The methods of the paper's Table 1 this suite implements (CCFDM as the paper and as its official code run it,
# SAC-CURL, DrQ, SAC-Pixel, SAC-State) and RAD, the other augmentation baseline it is compared with. Any other agent
# of the registry (drqv2 on its own protocol, an agent of yours) runs on the same grid by naming it:
# make reproduce METHODS=<name>  (python -m sweeps.launch paper_grid --methods <name>)
defaults:
  - _common
  - _self_
sweep:
  name: paper_grid
  methods: [ccfdm, ccfdm_code, curl, drq, rad, sac_pixel, sac_state]
