# @package _global_
# Your own task family:
#   python recipes/joint_opt.py task=custom family=my_module:MyFamily model.z_dim=2
# family: an import path module:Class of a TaskFamily subclass (my_module.py in the working
# directory or on PYTHONPATH), or the name of an installed iwvi.task_families entry point.
# Set model.z_dim to the number of task parameters that vary (the grid belief supports 1-3).
task: custom
family: ???
