# The CPU results campaign at 100k env steps: the paper's headline comparison (CCFDM, the official code's preset,
# against CURL) on reacher_easy, the claim the fewest CPU hours decide, and on cartpole_swingup, with the
# pixel agents a 2-core machine can afford there (the paper preset at batch 128 as the batch-size ablation's cell;
# the official code's preset for the other ablations), trained in the background by `make campaign`
# (python -m sweeps.operations.campaign). Runs live in the campaign's store outside the checkout; finished runs
# are harvested into results/runs.
defaults:
  - _common
  - _self_
sweep:
  name: cpu_campaign
  tasks: [cartpole_swingup, reacher_easy]
  methods: [ccfdm_code, ccfdm+batch_size_128, curl, rad, sac_pixel,
            ccfdm_code+no_curiosity, ccfdm_code+no_fdm, ccfdm_code+similarity_dot]
  seeds: [1, 2, 3, 4, 5]
  budget: 100000
queue:                       # the queue of a tool, not a sweep: `make campaign` trains it, `make sweep` does not offer it
  tool: sweeps.operations.campaign
  # Two runs at one thread each finish more env steps per hour on this machine's 2 cores than one run at two
  # (docs/campaign.md "Two runs at once"). A run's thread count is recorded and kept on resume.
  workers: 2
  threads: 1
  # Single runs beside the grid of sweep.methods (<task>/<method>/<seed>): DrQ-v2 on its own protocol, one seed, to
  # set beside its published curves (not a Table 1 column); reacher_easy's headline pair to the seeds the pages'
  # interval rule needs (analysis.stats.MIN_SEEDS, 7 a side).
  extra: [cartpole_swingup/drqv2/1, reacher_easy/ccfdm_code/6, reacher_easy/curl/6, reacher_easy/ccfdm_code/7,
          reacher_easy/curl/7]
  # The queue's head, in this order (<task>/<method>/<seed>); the other cells follow seed by seed in the order of
  # tasks and methods. Runs committed in results/runs already are skipped.
  order: [reacher_easy/ccfdm_code/1, reacher_easy/curl/1,      # the headline claim where the fewest CPU hours
          cartpole_swingup/drqv2/1,                            # decide it (811 vs 517 in the paper, 5 seeds)
          reacher_easy/ccfdm_code/2, reacher_easy/curl/2,      # DrQ-v2 beside its published curves, then
          reacher_easy/ccfdm_code/3, reacher_easy/curl/3,      # reacher_easy to 7 seeds a side, seed by seed
          reacher_easy/ccfdm_code/4, reacher_easy/curl/4,
          reacher_easy/ccfdm_code/5, reacher_easy/curl/5,
          reacher_easy/ccfdm_code/6, reacher_easy/curl/6,
          reacher_easy/ccfdm_code/7, reacher_easy/curl/7,
          cartpole_swingup/ccfdm_code/4, cartpole_swingup/curl/4,   # cartpole's headline comparison at 4, 5 seeds
          cartpole_swingup/ccfdm_code/5, cartpole_swingup/curl/5,
          cartpole_swingup/ccfdm_code+no_curiosity/2, cartpole_swingup/ccfdm_code+no_fdm/2,   # the FDM alone
          cartpole_swingup/ccfdm_code+no_curiosity/3, cartpole_swingup/ccfdm_code+no_fdm/3,   # (the ledger's pair)
          cartpole_swingup/rad/2, cartpole_swingup/sac_pixel/3,     # the rest of cartpole's 3-seed round
          cartpole_swingup/ccfdm+batch_size_128/2,
          cartpole_swingup/rad/3, cartpole_swingup/ccfdm+batch_size_128/3,
          cartpole_swingup/ccfdm_code+similarity_dot/2, cartpole_swingup/ccfdm_code+similarity_dot/3]
