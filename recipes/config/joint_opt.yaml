# Joint optimisation (Algorithm 2 with Algorithm 3): the main job.
# Every field of iwvi.config.RunConfig can be overridden, e.g.
#   python recipes/joint_opt.py task=cartpole seed=3 sac.total_transitions=50000 logger.backend=csv
defaults:
  - run_schema
  - task: pendulum
  - preset: default
  - shift: null
  - _self_

name: joint

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: runs/multirun
    subdir: ${name}/${task}/seed${seed}
  job:
    chdir: false
