agent:
  _target_: baselines.curl.CURLAgent
  name: curl
  obs_type: pixels
  render_size: 100
  crop_size: 84
  augmentation: crop
  crop_offsets: curl_code
  conv_init: delta_orthogonal
  tanh_log_det: epsilon
  batch_size: 128
  discount: 0.99
  hidden_dim: 1024
  feature_dim: 50
  encoder_tanh: false
  actor_lr: 0.001
  critic_lr: 0.001
  actor_betas:
  - 0.9
  - 0.999
  critic_betas:
  - 0.9
  - 0.999
  alpha_lr: 0.0001
  alpha_betas:
  - 0.5
  - 0.999
  init_temperature: 0.1
  actor_log_std_min: -10
  actor_log_std_max: 2
  actor_update_every: 2
  target_update_every: 2
  critic_tau: 0.01
  encoder_tau: 0.05
  num_target_augs: 1
  num_q_augs: 1
  aux_update_every: 1
  aux_lr: 0.001
  update_schedule: code
  double_encoder_step: true
task: reacher_easy
seed: 1
env_steps: 100000
action_repeat: 4
ablation: null
run_dir: results/runs/reacher_easy/curl/100k/seed1
device: auto
compute:
  conv_chunk: auto
  channels_last: auto
  precision: fp32
  tf32: false
  compile: false
  threads: 1
env:
  frame_stack: 3
  camera_id: 0
  shadow_size: null
  gl: auto
train:
  warmup_agent_steps: 1000
  replay_capacity: 100000
  replay_device: auto
  eval_every_env_steps: 10000
  eval_episodes: 10
  eval_at_start: true
  checkpoint_every_env_steps: 10000
  log_every_updates: 250
  progress: false
  rerun_eval: false
  rerun_eval_hook: ccfdm.view.record_training_eval
  tensorboard: true
logger:
  wandb: false
  wandb_project: ccfdm
  wandb_group: null
