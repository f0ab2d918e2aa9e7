# @package _global_
# HalfCheetah (mass × damping scale, each log-uniform on [0.5, 2]): a MuJoCo family
# (iwvi.tasks.mujoco; needs the mujoco extra). z_dim 2 (two parameters vary); decoder hidden
# 200, since 17 state dims need a wider decoder than the pendulum's 48 (docs/deviations.md,
# "Task families").
task: halfcheetah
model:
  z_dim: 2
  decoder_hidden: 200
