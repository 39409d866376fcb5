# @package _global_
# profile=tiny: a real but tiny run (a few seconds to minutes on a CPU; the scores mean nothing). The one
# small configuration of the tests, `make tune SMOKE=1`, `make smoke` and a GPU window's --tiny mode:
#   python -m ccfdm.train profile=tiny agent=rad env_steps=2000 run_dir=/tmp/tiny
agent:
  batch_size: 8
  hidden_dim: 64             # MLPs 64 wide (the suite's 1024 cost most of a tiny run's time)
  # 56-pixel inputs: crop agents render 64 and crop 56, the others render 56 (several times faster than 100/84)
  render_size: ${tiny_render_size:${agent.augmentation}}
  crop_size: 56
train:
  warmup_agent_steps: 40
  eval_every_env_steps: 1000
  eval_episodes: 1
  checkpoint_every_env_steps: 1000
  log_every_updates: 20
  replay_capacity: 2000
env:
  shadow_size: 1024
