# @package _global_
# Cart-pole swing-up (the paper's appendix, experiment settings): z_dim 2, decoder hidden 64.
task: cartpole
model:
  z_dim: 2
  decoder_hidden: 64
