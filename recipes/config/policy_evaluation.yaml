# Policy evaluation (Sect. V-A): how well plain and importance-weighted VI predict a fixed
# swing-up policy's behaviour in each of the 100 offline pendulum tasks.
#   python recipes/policy_evaluation.py seed=3
#   python recipes/policy_evaluation.py -m seed=0,1,2,3,4 hydra/launcher=joblib hydra.launcher.n_jobs=2
defaults:
  - policy_evaluation_schema
  - task: pendulum
  - preset: default
  - shift: null
  - _self_

name: policy_evaluation
bounds:
  random: false

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: runs/multirun
    subdir: ${name}/${task}/seed${seed}
  job:
    chdir: false
