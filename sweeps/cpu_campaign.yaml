# The CPU results campaign: cartpole_swingup at 100k env steps, the pixel agents a 2-core machine can
# afford (the paper preset at batch 128 as the batch-size ablation's cell), trained one run at a time in
# the background by `make campaign` (python -m sweeps.campaign), seed 1 of every method first.
# Runs live in the campaign's store outside the checkout; finished runs are harvested into results/runs.
defaults:
  - _common
  - _self_
sweep:
  name: cpu_campaign
  tasks: [cartpole_swingup]
  methods: [ccfdm_code, ccfdm+batch_size_128, curl, rad, sac_pixel]   # the queue's order within a seed
  seeds: [1, 2, 3]
  budget: 100000
