# DrQ-v2 (Yarats et al. 2022) as facebookresearch/drqv2 runs it (drqv2.py, cfgs/config.yaml, cfgs/task/*.yaml):
# a DDPG agent, not SAC, on its own protocol: action repeat 2 on every task, 4000 seed frames, 84x84 frames.
# Field types and ranges: DrQV2Config in baselines/drqv2.py. What differs from the official code: docs/presets.md.
_target_: baselines.drqv2.DrQV2Agent
name: drqv2
obs_type: pixels
render_size: 84
crop_size: 84                # no crop: the network sees the whole frame
augmentation: shift          # RandomShiftsAug: replicate pad, a 0..2 pad shift by bilinear grid_sample
aug_pad: 4
action_repeat: 2             # cfgs/config.yaml, every task; the run's action_repeat follows it
num_expl_steps: 2000         # uniform actions; num_seed_frames 4000 at action repeat 2 is also the trainer's warm-up
# walker tasks: nstep 1, batch 512 (cfgs/task/walker_*.yaml)
batch_size: ${by_task:${task},{walker_walk:512,walker_stand:512,walker_run:512},256}
nstep: ${by_task:${task},{walker_walk:1,walker_stand:1,walker_run:1},3}
discount: 0.99
lr: ${by_task:${task},{humanoid_stand:8e-5,humanoid_walk:8e-5,humanoid_run:8e-5},1e-4}
feature_dim: ${by_task:${task},{humanoid_stand:100,humanoid_walk:100,humanoid_run:100},50}
hidden_dim: 1024
critic_target_tau: 0.01
update_every_steps: 2        # agent steps
# the exploration stddev over agent steps: easy tasks (cartpole_swingup, ball_in_cup_catch, finger_spin, walker_walk
# ...) linear(1.0,0.1,100000) (cfgs/task/easy.yaml); medium tasks 500000 (medium.yaml); humanoid 2000000 (hard.yaml)
stddev_schedule: "${by_task:${task},{acrobot_swingup:'linear(1.0,0.1,500000)',cartpole_swingup_sparse:'linear(1.0,0.1,500000)',cheetah_run:'linear(1.0,0.1,500000)',finger_turn_easy:'linear(1.0,0.1,500000)',finger_turn_hard:'linear(1.0,0.1,500000)',hopper_hop:'linear(1.0,0.1,500000)',quadruped_run:'linear(1.0,0.1,500000)',quadruped_walk:'linear(1.0,0.1,500000)',reacher_easy:'linear(1.0,0.1,500000)',reacher_hard:'linear(1.0,0.1,500000)',walker_run:'linear(1.0,0.1,500000)',humanoid_stand:'linear(1.0,0.1,2000000)',humanoid_walk:'linear(1.0,0.1,2000000)',humanoid_run:'linear(1.0,0.1,2000000)'},'linear(1.0,0.1,100000)'}"
stddev_clip: 0.3
