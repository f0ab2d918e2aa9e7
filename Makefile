# iwvi developer entry points. `make run` and `make test` work on a fresh machine:
# they create .venv, install torch 2.13.0 (CPU) first, then the package with its extras
# (dev, wandb, and mujoco for the MuJoCo families).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DOCS_STAMP := $(VENV)/.installed-docs
SWEEP_STAMP := $(VENV)/.installed-sweep
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export WANDB_MODE ?= offline

.PHONY: venv run test test-fast lint bench docs clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e ".[dev,wandb,mujoco]"
	touch $(STAMP)

# the Ray launcher (hydra-ray-launcher pins cloudpickle<3, so joblib drops to 1.5): only the
# test command installs it, so that CI runs the multirun test on a local Ray cluster
$(SWEEP_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[sweep]"
	touch $(SWEEP_STAMP)

$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[docs]"
	touch $(DOCS_STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(BIN)/python recipes/joint_opt.py $(ARGS)

test: $(SWEEP_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest $(PYTEST_ARGS)

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow" $(PYTEST_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

bench: $(STAMP)
	$(BIN)/python -m benchmarks $(ARGS)

# Table 1: both tasks x seeds 0-4 as one Hydra multirun, two runs side by side (joblib, one
# thread each). A finished run resumes from its checkpoint and returns at once, so a rerun
# only does what is missing. Runs recorded in results/ whose run dirs are gone can be left
# out: make table1 TABLE1_TASKS=pendulum TABLE1_SEEDS=0,1,3. Other launchers:
# docs/how-to/sweeps.md.
# PRESET=paper makes it at the paper's settings (run dirs runs/joint/paper/<task>/seed<k>).
TABLE1_TASKS ?= pendulum,cartpole
TABLE1_SEEDS ?= 0,1,2,3,4
PRESET ?= default
SWEEP_SUBDIR = 'hydra.sweep.subdir=$${name}/$${preset}/$${task}/seed$${seed}'
.PHONY: table1 shift-study oracle
table1: $(STAMP)
	$(BIN)/python recipes/joint_opt.py -m preset=$(PRESET) task=$(TABLE1_TASKS) seed=$(TABLE1_SEEDS) $(SWEEP_SUBDIR) hydra/launcher=joblib hydra.launcher.n_jobs=2

# Where importance weighting matters: Table 1 on shifted offline data, one regime of
# recipes/config/shift/ at a time (its task is the regime's first word; run dirs
# runs/joint/shift_<regime>/<task>/seed<k>): make shift-study SHIFT_REGIME=pendulum_down_weak
SHIFT_REGIME ?= cartpole_down
SHIFT_TASK ?= $(firstword $(subst _, ,$(SHIFT_REGIME)))
SHIFT_SEEDS ?= 0,1,2
shift-study: $(STAMP)
	$(BIN)/python recipes/joint_opt.py -m shift=$(SHIFT_REGIME) task=$(SHIFT_TASK) seed=$(SHIFT_SEEDS) 'hydra.sweep.subdir=$${name}/shift_$(SHIFT_REGIME)/$${task}/seed$${seed}' hydra/launcher=joblib hydra.launcher.n_jobs=2

# The oracle (SAC with the true parameters), trained until ORACLE_PATIENCE checks in a row (one
# per 5,000 transitions) have not beaten its best, at most ORACLE_TRANSITIONS transitions, its
# best checked iterate kept, on several seeds: runs/bounds/<task>/seed<k>/bounds.json.
ORACLE_TASKS ?= pendulum,cartpole
ORACLE_SEEDS ?= 0,1
ORACLE_TRANSITIONS ?= 300000
ORACLE_PATIENCE ?= 10
oracle: $(STAMP)
	$(BIN)/python recipes/bounds.py -m task=$(ORACLE_TASKS) seed=$(ORACLE_SEEDS) bounds.oracle_transitions=$(ORACLE_TRANSITIONS) bounds.oracle_patience=$(ORACLE_PATIENCE) hydra/launcher=joblib hydra.launcher.n_jobs=2

# Policy evaluation (Sect. V-A) over 5 seeds, then the reproduction report (docs/results.md).
.PHONY: policy-eval report
# PE_SHIFT=pendulum_down_weak runs it on that regime's offline data (recipes/config/shift/).
PE_SEEDS ?= 0,1,2,3,4
PE_SHIFT ?=
policy-eval: $(STAMP)
	$(BIN)/python recipes/policy_evaluation.py -m preset=$(PRESET) seed=$(PE_SEEDS) $(if $(PE_SHIFT),shift=$(PE_SHIFT) 'hydra.sweep.subdir=$${name}/shift_$(PE_SHIFT)/$${task}/seed$${seed}',$(SWEEP_SUBDIR)) hydra/launcher=joblib hydra.launcher.n_jobs=2

# Offline-RL peers beside iwvi (recipes/baselines.py, docs/concepts.md "Peers"): each algorithm
# and context on each seed's own offline data (the main job's run dir; collected as the main job
# would where it does not exist), two side by side. A finished peer returns at once on a rerun.
# A context=belief peer of a run with no checkpoint fits the main job's plain model once in
# <run_dir>/peers/model: the first sweep over a seed should hold one belief peer.
PEER_TASKS ?= halfcheetah
PEER_SEEDS ?= 0,1,2,3,4
PEER_ALGOS ?= td3bc,iql,bc
PEER_CONTEXTS ?= none
.PHONY: peers
peers: $(STAMP)
	$(BIN)/python recipes/baselines.py -m preset=$(PRESET) task=$(PEER_TASKS) seed=$(PEER_SEEDS) algo=$(PEER_ALGOS) context=$(PEER_CONTEXTS) hydra/launcher=joblib hydra.launcher.n_jobs=2

report: $(STAMP)
	$(BIN)/python recipes/report.py $(ARGS)

# The doc site (mkdocs.yml, docs/): fails on any warning, broken link or bad reference.
docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache site
