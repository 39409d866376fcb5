# CCFDM as the paper describes it (Nguyen et al. 2021, Sec. IV-V): docs/presets.md.
defaults:
  - _representation
  - _self_
_target_: ccfdm.agent.CCFDMAgent
name: ccfdm
augmentation: crop
crop_offsets: curl_code      # "all other settings are the same as CURL": CURL's code draws 0..15
actor_lr: ${by_task:${task},{cheetah_run:2e-4},1e-3}    # CURL's per-task lr (2e-4 on cheetah_run)
critic_lr: ${by_task:${task},{cheetah_run:2e-4},1e-3}
batch_size: 512              # "the batch size is set to 512"
critic_tau: 0.01
encoder_tau: 0.01            # "The EMA coefficient tau = 0.01" (momentum / key encoder)
aux_lr: 1e-3                 # FDM: Adam, default parameters, lr 1e-3
aux_update_every: 1          # the contrastive loss every update (Algorithm 1)
update_schedule: aux_first   # Algorithm 1's order: the contrastive step (f_q, h, g), then the RL step at the
                             # new weights; the ablation schedule_merged joins both losses in one backward
similarity: bilinear         # bilinear q'^T W k' | dot q'^T k'
fdm: true                    # false: the "no FDM" ablation (InfoNCE between q and the key of o itself)
curiosity: true              # false: the "no curiosity" ablation
intrinsic_weight: 0.2        # C
intrinsic_decay: 2.0e-5      # gamma, per env step
curiosity_error: l2          # FDM prediction error ||q' - k'||_2 (official code); or cosine = 1 - cos
curiosity_query: online      # q' = g(f_q(o), h(a)) as in the paper's Fig. 2
curl_weight: 0.0             # InfoNCE on the FDM prediction only
fdm_hidden_dim: 50
fdm_hidden_layers: 2         # "two hidden layers of 50 ReLU units"
fdm_init: orthogonal         # as CURL's networks
