# @package _global_
# Covariate-shift regime "pendulum_down_weak" (docs/results/covariate-shift.md):
# every offline episode starts hanging nearly still (θ ∈ π ± 0.1π, |θ̇| <= 0.5)
# and the uniform behaviour acts in 70% of the torque range. Only 0.12% of the offline states
# lie within 0.25π of upright (2.5% with the family's initial law and full torques), while
# the evaluation tasks keep the family's initial law.
#   python recipes/joint_opt.py task=pendulum shift=pendulum_down_weak seed=0
run_dir: runs/${name}/shift_pendulum_down_weak/${task}/seed${seed}
data:
  initial_low: [2.827433, -0.5]
  initial_high: [3.455752, 0.5]
  action_scale: 0.7
