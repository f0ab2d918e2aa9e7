# Two-stage optimisation (Algorithm 1): the joint trainer with one outer iteration.
defaults:
  - joint_opt
  - _self_

name: two_stage
joint:
  outer_iterations: 1
