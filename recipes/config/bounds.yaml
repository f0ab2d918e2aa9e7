# Random and oracle bounds on the evaluation tasks of joint_opt / two_stage.
defaults:
  - joint_opt
  - _self_

name: bounds
bounds:
  random: true
  oracle: true
