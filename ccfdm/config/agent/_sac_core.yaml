# The SAC core's constants (CURL / CCFDM code, docs/protocol.md). Agents include this file and
# change only what their paper changes.
# Field types and ranges: ccfdm/harness/agent_schema.py (SACConfig), checked once before any compute.
_target_: ccfdm.harness.sac.SACAgent
name: sac_core  # agents override it
obs_type: pixels
render_size: 100             # rendered frame size; crop agents train on random 84 crops of it
crop_size: 84
augmentation: crop           # crop | shift | none
crop_offsets: all            # random-crop offsets: all = 0..render-crop (RAD's code); curl_code = 0..render-crop-1 (CURL's code)
conv_init: delta_orthogonal  # delta_orthogonal (CURL / SAC-AE code) | orthogonal (whole kernel, DrQ code)
tanh_log_det: epsilon        # log(1 - tanh(u)^2 + 1e-6) (CURL / SAC-AE code) | exact (DrQ's TanhTransform)
batch_size: 128              # CURL/CCFDM public scripts; their papers say 512 (record which)
discount: 0.99
hidden_dim: 1024
feature_dim: 50
encoder_tanh: false
actor_lr: 1e-3
critic_lr: 1e-3
actor_betas: [0.9, 0.999]
critic_betas: [0.9, 0.999]
alpha_lr: 1e-4
alpha_betas: [0.5, 0.999]
init_temperature: 0.1
actor_log_std_min: -10
actor_log_std_max: 2
actor_update_every: 2
target_update_every: 2
critic_tau: 0.01             # Q heads
encoder_tau: 0.05            # encoder (also the contrastive key encoder where there is one)
num_target_augs: 1           # DrQ's K
num_q_augs: 1                # DrQ's M
