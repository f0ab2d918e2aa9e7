# Main job. Every value here can be overridden on the command line, e.g. `task=cartpole seed=3`.
defaults:
  - _self_

task: pendulum          # task family: pendulum | cartpole
variant: paper          # paper (the appendix) | ref (the authors' code)
seed: 0                 # seeds data collection and everything after it
device: cpu

data:
  num_tasks: 100        # M: tasks in the offline data
  num_transitions: 200  # N: transitions per task (one episode of a uniform-random policy)
  num_validation: 20    # tasks 0..num_validation-1 validate, the rest train

hydra:
  run:
    dir: runs/${task}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
