# @package _global_
# preset=paper: the paper's algorithm, and the authors' code where the paper is silent or
# where the code is what produced the paper's numbers (docs/deviations.md, "Presets"). One
# line per difference from preset=default; the comment names its row of the Presets table.
preset: paper
run_dir: runs/${name}/paper/${task}/seed${seed}
variant: authors                   # row "task family" (cart-pole: the authors' environment)
model:
  angle_features: false            # row "angle inputs of the model"
  normalize_encoder_inputs: false  # row "encoder input normalisation"
vae_fit:
  valid_noise: fresh               # row "validation noise"
ratio:
  standardize_inputs: false        # row "inputs of ŵ and û"
  oversample: 3                    # row "simulated occupancy D̂_m"
  occupancy_envs: 1                # row "simulated occupancy D̂_m"
  first_start: rest                # row "simulated occupancy D̂_m"
  fit:
    keep: last                     # row "epoch a fit keeps"
    score_initial: true            # row "epoch a fit keeps"
    tasks_per_step: 1              # row "tasks per gradient step"
penalty:
  standardize_inputs: false        # row "inputs of ŵ and û"
  shift_by_h_min: true             # row "penalised reward"
  model_loss_kl: kl_over_n         # row "KL term of ℓ̃"
  model_loss_weighting: unnormalised  # row "importance weights in ℓ̃"
  conditioning: belief             # row "what û reads in the simulation"
  h_min_z: sample                  # row "z of h̃_min"
  divergence_mode: add             # row "divergence rule"
  fit:
    tasks_per_step: 1              # row "tasks per gradient step"
    valid_noise: fresh             # row "validation noise"
joint:
  iw_vae_keep: last                # row "epoch a fit keeps"
  final_ratio_refit: true          # row "final ratio refit"
  stop: never                      # row "MM step between iterations"
sac:
  angle_features: false            # row "angle inputs of actor and critics"
  check_every: 0                   # row "iterate a planning phase returns"
  warm_start: warm_optimizer       # row "warm start of the joint SAC"
  bf16: false                      # row "SAC precision"
  actor_std: exp_clamp             # row "SAC actor"
  init: xavier                     # row "SAC actor"
  update_order: critic_first       # row "SAC update order"
objective:
  accept_if_not_worse: false       # row "MM step between iterations"
