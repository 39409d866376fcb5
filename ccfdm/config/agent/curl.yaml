# CURL (Srinivas et al. 2020): SAC + random crop + InfoNCE (bilinear W) against the momentum
# encoder, every update; lr 2e-4 on cheetah (CURL paper); batch 128 as the public scripts (paper: 512).
defaults:
  - _representation
  - _self_
_target_: baselines.curl.CURLAgent
name: curl
augmentation: crop
crop_offsets: curl_code      # utils.random_crop: randint(0, 16) -> 0..15
actor_lr: ${by_task:${task},{cheetah_run:2e-4},1e-3}
critic_lr: ${by_task:${task},{cheetah_run:2e-4},1e-3}
aux_lr: 1e-3                 # CURL's encoder_lr
aux_update_every: 1
double_encoder_step: true    # faithful: the official code steps the encoder twice per contrastive loss
