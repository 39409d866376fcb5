# RAD (Laskin et al. 2020): SAC + random crop 100 -> 84. lr 2e-4 on cheetah as CURL/RAD.
defaults:
  - _sac_core
  - _self_
_target_: baselines.rad.RADAgent
name: rad
augmentation: crop
crop_offsets: all            # RAD's crop draws 0..16
actor_lr: ${by_task:${task},{cheetah_run:2e-4},1e-3}
critic_lr: ${by_task:${task},{cheetah_run:2e-4},1e-3}
