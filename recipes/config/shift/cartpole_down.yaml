# @package _global_
# Covariate-shift regime "cartpole_down" (docs/results/covariate-shift.md):
# every offline episode starts with the pole hanging (θ ∈ π ± 0.1π), the cart
# near the centre and nearly still; the behaviour stays uniform over the full force range.
# Only 0.6% of the offline states lie within 0.25π of upright (10.8% with the family's
# initial law), while the evaluation tasks keep the family's initial law.
#   python recipes/joint_opt.py task=cartpole shift=cartpole_down seed=0
run_dir: runs/${name}/shift_cartpole_down/${task}/seed${seed}
data:
  initial_low: [-0.5, -0.5, 2.827433, -0.5]
  initial_high: [0.5, 0.5, 3.455752, 0.5]
