# @package _global_
# Viscous pendulum (the paper's appendix, experiment settings): z_dim 1, decoder hidden 48.
task: pendulum
model:
  z_dim: 1
  decoder_hidden: 48
