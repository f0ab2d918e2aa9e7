# @package _global_
# preset=paper: the paper's algorithm, and the authors' code where the paper is silent
# (docs/concepts.md, "The MM loop"). One line per difference from preset=default; the comment names its row of the
# "Presets" table in docs/deviations.md.
preset: paper
run_dir: runs/${name}/paper/${task}/seed${seed}
model:
  angle_features: false            # row "angle inputs of the model"
  normalize_encoder_inputs: false  # row "encoder input normalisation"
ratio:
  standardize_inputs: false        # row "inputs of ŵ and û"
  fit:
    keep: last                     # row "epoch a fit keeps"
    score_initial: false           # row "epoch a fit keeps"
penalty:
  standardize_inputs: false        # row "inputs of ŵ and û"
  shift_by_h_min: true             # row "penalised reward"
  model_loss_kl: kl_over_n         # row "KL term of ℓ̃"
  divergence_mode: add             # row "divergence rule"
joint:
  iw_vae_keep: last                # row "epoch a fit keeps"
  final_ratio_refit: true          # row "final ratio refit"
sac:
  angle_features: false            # row "angle inputs of actor and critics"
  check_every: 0                   # row "iterate a planning phase returns"
  warm_start: warm_optimizer       # row "warm start of the joint SAC"
  bf16: false                      # row "SAC precision"
objective:
  accept_if_not_worse: false       # row "MM step between iterations"
