# Offline-RL peers on a run's own offline data, evaluated on its evaluation tasks
# (docs/concepts.md, "Peers"). run_dir is the main job's run directory (the default: the
# one recipes/joint_opt.py uses for the same task, preset and seed); the peer writes to
# <run_dir>/peers/<algo>-<context>/.
#   python recipes/baselines.py task=halfcheetah seed=0 algo=td3bc
#   python recipes/baselines.py run_dir=runs/joint/halfcheetah/seed0 algo=iql context=belief
#   python recipes/baselines.py -m task=pendulum seed=0,1,2 algo=td3bc,iql,cql,bc hydra/launcher=joblib hydra.launcher.n_jobs=2
defaults:
  - peer_schema
  - task: pendulum
  - preset: default
  - shift: null
  - _self_

name: joint  # the main job's name: run_dir resolves to its run directory

hydra:
  run:
    dir: ${run_dir}/peers/${algo}-${context}
  sweep:
    dir: runs/multirun
    subdir: peers/${task}/seed${seed}/${algo}-${context}
  job:
    chdir: false
