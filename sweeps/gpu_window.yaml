# The queue of a GPU window (python -m sweeps.operations.gpu_window, make gpu-window), in table order: the paper's
# tasks one after another (cartpole_swingup first) at 100k env steps, seeds 1-5 of each pixel method in turn.
defaults:
  - _common
  - _self_
sweep:
  name: gpu_window
  # the PlaNet / CURL benchmark order: cartpole_swingup first (the CPU campaign's task, so the two compare soonest)
  tasks: [cartpole_swingup, reacher_easy, cheetah_run, ball_in_cup_catch, finger_spin, walker_walk]
  methods: [ccfdm, curl, rad, drq, sac_pixel, ccfdm_code]
  budget: 100000
queue:                       # the queue of a tool, not a sweep: `make gpu-window` trains it, `make sweep` does not offer it
  tool: sweeps.operations.gpu_window
