# The CPU results campaign: cartpole_swingup at 100k env steps, the pixel agents a 2-core machine can
# afford (the paper preset at batch 128 as the batch-size ablation's cell; the official code's preset for
# the other ablations), trained in the background by `make campaign` (python -m sweeps.operations.campaign).
# Runs live in the campaign's store outside the checkout; finished runs are harvested into results/runs.
defaults:
  - _common
  - _self_
sweep:
  name: cpu_campaign
  tasks: [cartpole_swingup]
  methods: [ccfdm_code, ccfdm+batch_size_128, curl, rad, sac_pixel,
            ccfdm_code+no_curiosity, ccfdm_code+no_fdm, ccfdm_code+similarity_dot]
  seeds: [1, 2, 3]
  budget: 100000
queue:                       # the queue of a tool, not a sweep: `make campaign` trains it, `make sweep` does not offer it
  tool: sweeps.operations.campaign
  # Two runs at one thread each finish more env steps per hour on this machine's 2 cores than one run at two
  # (docs/campaign.md "Two runs at once"). A run's thread count is recorded and kept on resume.
  workers: 2
  threads: 1
  # The queue's head, in this order (<method>/<seed>); the other cells follow seed by seed in methods' order.
  # Runs committed in results/runs already are skipped.
  order: [ccfdm_code/2, ccfdm+batch_size_128/1,                       # the seed-2 round; batch 128 under Algorithm 1
          curl/2, ccfdm_code/3, curl/3,                               # CCFDM (official code) against CURL at 3 seeds
          ccfdm_code+no_curiosity/1, ccfdm_code+no_fdm/1, ccfdm_code+similarity_dot/1,   # the ablations
          rad/2, sac_pixel/2, ccfdm+batch_size_128/2, rad/3, sac_pixel/3, ccfdm+batch_size_128/3]
