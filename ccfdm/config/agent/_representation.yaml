# The settings of an auxiliary representation loss on the SAC core's encoder (CURL, CCFDM), on top of the core's.
# Field types and ranges: ccfdm/harness/agent_schema.py (RepresentationConfig).
defaults:
  - _sac_core
  - _self_
aux_update_every: 1
aux_lr: 1e-3
update_schedule: code        # code: critic, actor, target, aux | aux_first: Algorithm 1 of CCFDM | merged: critic + aux in one backward
double_encoder_step: false
