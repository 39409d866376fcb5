# SAC-state: SAC on the proprioceptive state (the paper's "SAC State" upper bound); MLP only.
defaults:
  - _sac_core
  - _self_
_target_: baselines.sac_state.SACStateAgent
name: sac_state
obs_type: state
augmentation: none
