# DrQ (Kostrikov et al. 2021): 84x84 frames, random shift, K=M=2, tanh encoder head, batch 512.
defaults:
  - _sac_core
  - _self_
_target_: baselines.drq.DrQAgent
name: drq
render_size: 84
crop_size: 84
augmentation: shift
batch_size: 512
encoder_tanh: true
conv_init: orthogonal        # utils.weight_init: orthogonal_ over the whole 4-D kernel, ReLU gain
tanh_log_det: exact          # SquashedNormal's TanhTransform: 2 (log 2 - u - softplus(-2u))
num_target_augs: 2           # K
num_q_augs: 2                # M
alpha_lr: 1e-3
alpha_betas: [0.9, 0.999]
encoder_tau: 0.01            # DrQ soft-updates the whole critic, encoder included, with tau 0.01
