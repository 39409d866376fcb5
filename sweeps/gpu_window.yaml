# The queue of a GPU window (python -m sweeps.gpu_window, make gpu-window), in table order: the paper's
# tasks one after another (cartpole_swingup first) at 100k env steps, seeds 1-5 of each pixel method in turn.
defaults:
  - _common
  - _self_
sweep:
  name: gpu_window
  methods: [ccfdm, curl, rad, drq, sac_pixel, ccfdm_code]
  budget: 100000
