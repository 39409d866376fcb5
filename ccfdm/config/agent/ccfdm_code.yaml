# CCFDM as the official code runs it (thanhkaist/CCFDM1, curl_sac_e2e_curiosity.py and its
# scripts): docs/presets.md. Sequential optimizer steps in the code's order.
defaults:
  - _representation
  - _self_
_target_: ccfdm.agent.CCFDMAgent
name: ccfdm_code
augmentation: crop
crop_offsets: curl_code      # utils.random_crop: randint(0, 16) -> 0..15
batch_size: 128
critic_tau: 0.01
encoder_tau: 0.05            # key encoder = target encoder, tau 0.05 every 2nd update
aux_lr: 1e-3
aux_update_every: 2          # cpc_update_freq 2 in the scripts
update_schedule: code        # critic -> actor -> target EMA -> contrastive step
double_encoder_step: true    # encoder in both the encoder and the CURL Adam optimizers
similarity: bilinear
fdm: true
curiosity: true
intrinsic_weight: 0.2
intrinsic_decay: 2.0e-5
curiosity_error: l2
curiosity_query: target      # r_i from g(f_k(o), h(a)) vs f_k(o'), target encoder on both
curl_weight: 0.2             # 0.8 FDM-InfoNCE + 0.2 CURL-InfoNCE, one shared W
fdm_hidden_dim: 50
fdm_hidden_layers: 1         # action embedding |A|->50->50, predictor 100->50->50
fdm_init: torch_default      # weight_init is never applied to the module holding h and g
