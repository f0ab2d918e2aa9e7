# Hydra's Ray launcher (hydra-ray-launcher, extra `sweep`) attached to a running Ray cluster:
#   ray start --head --num-cpus=2 ...          (on the head; `ray start --address=HEAD:6379` on others)
#   RAY_ADDRESS=HEAD:6379 python recipes/joint_opt.py -m seed=0,1,2,3,4 hydra/launcher=ray_cluster
# or hydra.launcher.ray.init.address=HEAD:6379 instead of RAY_ADDRESS; with neither, ray.init()
# starts a private local cluster. One job per CPU, one torch/OpenMP thread each. Workers run in
# the directory of their node's `ray start`: start it from the checkout, or pass absolute run_dir
# and hydra.sweep.dir (docs/performance.md, "Sweeps").
defaults:
  - ray

ray:
  init:
    address: ${oc.env:RAY_ADDRESS,null}
    # hydra-ray-launcher 1.2.2 sets object_store_memory=75 MB unless the key exists, and Ray 2.x
    # refuses that when connecting to an existing cluster (hydra issue #2893); null passes nothing.
    object_store_memory: null
    runtime_env:
      # the variables every worker process starts with: one OpenMP/MKL thread per job
      env_vars:
        OMP_NUM_THREADS: "1"
        MKL_NUM_THREADS: "1"
  remote:
    num_cpus: 1
