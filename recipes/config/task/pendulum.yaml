# @package _global_
# Viscous pendulum (SPEC §1, §3): z_dim 1, decoder hidden 48.
task: pendulum
model:
  z_dim: 1
  decoder_hidden: 48
