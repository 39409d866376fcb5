# python -m ccfdm.train agent=<name> task=<task> seed=<n> env_steps=<budget> run_dir=<path>
# Budgets and evaluation steps count env (physics) steps = agent steps x action repeat.
defaults:
  - agent: sac_pixel
  - _self_
  - profile: null            # profile=tiny: the small test configuration (config/profile/tiny.yaml)
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

task: cartpole_swingup
seed: 1
env_steps: 100000            # training budget in env steps (100k / 500k in the paper's Table 1)
action_repeat: ${protocol_action_repeat:${task},${oc.select:agent.action_repeat,null}}   # the protocol's per-task
                             # value (docs/protocol.md), or the agent's own protocol's (drqv2: 2); override allowed
ablation: null               # a label suffix for ablation runs: method = <agent.name>+<ablation>
run_dir: ${run_dir_for:results/runs,${task},${method_label:${agent.name},${ablation},${compute.precision}},${env_steps},${seed}}
device: auto                 # auto: cuda if available, else cpu

compute:                     # how the conv trunk runs (docs/tools.md "Speed"); meta.json records the choice
  conv_chunk: auto           # samples per conv pass: auto = measured on this device (cached); 0 = the whole batch
  channels_last: auto        # auto = measured | true | false (NHWC activations and kernels)
  precision: fp32            # fp32 | bf16 (autocast of the conv passes: a different experiment, "+bf16" in the method label)
  # Speed levers of a CUDA device (a GPU window's bench chooses them); meta.json's speed_levers records what was
  # on. Like `device`, they change how the same config runs, not the config (no part of its fingerprint).
  tf32: false                # TF32 matmuls and convolutions (false: exact fp32, also for cuDNN's convolutions)
  compile: false             # torch.compile of the conv trunks (critic and target)
  threads: auto              # CPU threads of torch ops: auto = torch's default (one per core). Recorded in meta.json
                             # and kept on resume (it changes the floating-point path); not part of the fingerprint

env:
  frame_stack: 3
  camera_id: 0
  shadow_size: null          # null keeps the model's own shadow map (faithful); 1024 renders ~1.5x faster on CPU
  gl: auto                   # auto tries EGL then OSMesa; or egl / osmesa. MUJOCO_GL, when set, wins

train:
  warmup_agent_steps: ${oc.select:agent.num_expl_steps,1000}   # uniform random actions, no updates (drqv2: its own)
  replay_capacity: 100000    # slots (one frame each; episode-start frames take a slot too)
  replay_device: auto        # auto: the training device, so sampling needs no host round trip
  eval_every_env_steps: 10000
  eval_episodes: 10
  eval_at_start: true        # also evaluate at env step 0
  checkpoint_every_env_steps: 10000   # checkpoints land on the first episode end past each interval
  checkpoint_every_minutes: 20        # and on wall time: the last episode end before it passes (null: steps only)
  log_every_updates: 250
  progress: true
  rerun_eval: false          # record the first episode of each evaluation to <run_dir>/rerun/ (ccfdm.view)
  rerun_eval_hook: ccfdm.view.record_training_eval   # what rerun_eval calls after each evaluation (located by name)
  tensorboard: true          # TensorBoard scalars and hparams in <run_dir>/tensorboard/ (needs the tensorboard extra)

logger:                      # views of the CSV records beside TensorBoard (bookkeeping keys: no part of the fingerprint)
  wandb: false               # W&B: the same scalars live, the config as W&B config (the wandb extra); WANDB_MODE, default offline
  wandb_project: ccfdm
  wandb_group: null          # null: the study's name for a tune trial, else <task>/<method>/<budget>; a sweep sets its name

hydra:
  help:                      # the agents of the registry (ccfdm.harness.agent_registry.agent_names), not the core file they include
    template: |-
      python -m ccfdm.train agent=<agent> task=<task> seed=<n> env_steps=<budget> run_dir=<path> [key=value ...]

      Agents: ${agent_list:}
      Tasks: any dm_control suite task by name (e.g. cartpole_swingup, walker_walk).

      == Config (every key can be overridden: key=value) ==
      $CONFIG
  run:
    dir: .                   # run_dir is ours; Hydra writes nothing (output_subdir null, no log files)
  output_subdir: null
  job:
    chdir: false
