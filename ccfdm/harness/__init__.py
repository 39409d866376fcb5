"""The harness every method runs on; it imports no method. Its rooms, one module each:

The algorithm's parts
    sac             the SAC core the SAC agents build on (the four named steps of an update), SAC alone;
                    DrQ-v2 (DDPG-style) meets agent_interface without it
    representation  what the SAC agents with a representation loss share (its optimizers, its schedule)
    nets            the CURL / RAD / CCFDM networks (SAC-AE lineage)
    losses          losses more than one method uses (contrastive logits, InfoNCE)
    augment         batched image augmentations on the device
    replay          the replay buffer: each frame stored once, frame stacks rebuilt by index
Environments and the protocol
    envs            dm_control tasks as pixel (or state) environments
    perturb         the versioned visual perturbations of the generalization test
    benchmark       the benchmark protocol (action repeats, budgets, evaluation)
Configs, one room per question
    hydra_config    the Hydra config without torch: resolvers and `compose`
    validation      every value checked before compute; the agent built from the config
    agent_schema    the agents' typed fields, their types and ranges
    agent_registry  the one list of agents (one config file each)
    agent_interface  what the loop, checkpoints and tools ask of an agent (act, update, state), SAC or not
    ablations       the one table of ablations (label -> agent overrides)
    method_labels   what a method label stands for, and whether a run's recorded config still is that
The training loop and a run's records
    loop            the one training loop
    run_record      a run's records, one module: their layout, the atomic write, the CSV logs, and `RunRecord`,
                    their one owner through a run's life (meta.json and its seal, the logs, the checkpoint, the
                    record digests a checkpoint vouches for)
    checkpoints     a trained run's checkpoint loaded for its tools; a finished run's final networks
    provenance      git state, fingerprints, thread counts and CPU platforms of a run
    recordings      a finished run's final Rerun recording read back, and its checks
    tensorboard_sink, wandb_sink  the scalars beside the CSVs, in TensorBoard and in W&B
Compute and the process
    compute         how the conv trunk runs on the present device (chunks, memory format)
    measure         measurements the bench and a GPU window share
    runtime         the device, seeding and the global random generators
    interrupts      SIGTERM and SIGINT as a request to stop at the next safe point
    faults          failpoints at I/O boundaries, set only by tests
"""
