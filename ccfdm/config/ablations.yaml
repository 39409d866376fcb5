# Ablation label -> the agent overrides it stands for: the one table of ablations. A run of method
# <agent>+<label> trains with these overrides plus the top-level `ablation=<label>` (so meta.json's method is
# <agent>+<label>); labels compose with "+" (<agent>+batch_size_128+schedule_merged). The sweeps read this
# table (sweeps/_common.yaml), and the analysis reads it to tell which preset a committed run's config is
# (ccfdm.harness.method_labels). A label whose overrides equal an agent's own defaults is the plain agent's run.
no_curiosity: [agent.curiosity=false]
# No FDM: no forward model, hence no prediction error and no curiosity; what is left is CURL's contrast
# (q against the key of o itself) with the agent's other settings (docs/presets.md "The no-FDM ablation").
# The settings only the FDM reads are deleted (~), so the run's config holds none that has no effect.
no_fdm: [agent.fdm=false, agent.curiosity=false, ~agent.intrinsic_weight, ~agent.intrinsic_decay,
         ~agent.curiosity_error, ~agent.curiosity_query, ~agent.curl_weight, ~agent.fdm_hidden_dim,
         ~agent.fdm_hidden_layers, ~agent.fdm_init]
similarity_bilinear: [agent.similarity=bilinear]
similarity_dot: [agent.similarity=dot]
batch_size_128: [agent.batch_size=128]
batch_size_256: [agent.batch_size=256]
batch_size_512: [agent.batch_size=512]
# The critic and contrastive losses in one backward through one conv pass (one reading of the paper's
# "updates ... simultaneously"); the paper preset's default is Algorithm 1's order (aux_first).
schedule_merged: [agent.update_schedule=merged]
schedule_code: [agent.update_schedule=code]
