# Table 1: six tasks x every agent of the registry x five seeds at 500k env steps (evaluations at 100k and 500k
# included): 30 runs per agent.  python -m sweeps.launch paper_grid   (or: make reproduce)
defaults:
  - _common
  - _self_
sweep:
  name: paper_grid
  methods: ${agent_names:}   # every agent of the registry (ccfdm/config/agent/)
