# Every target sets up what it needs on first use; `make install` does only the set-up.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The same pin gives the local CPU build on the project's CPU machines and PyPI's CUDA build on a GPU box.
TORCH_VERSION ?= 2.13.0
export MPLBACKEND ?= Agg

.PHONY: install system-deps test smoke bench table curves wheelhouse clean-venv first-run

install: $(STAMP)

# constraints.txt pins every transitive dependency to the tested versions (torch aside: TORCH_VERSION);
# `make lock` regenerates it from the installed environment.
LOCK := constraints.txt
$(STAMP): pyproject.toml $(LOCK)
	@$(MAKE) --no-print-directory system-deps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "torch==$(TORCH_VERSION)"
	$(PY) -m pip install -q -c $(LOCK) -e ".[test,postgres,tensorboard]"
	touch $(STAMP)

.PHONY: lock
lock: $(STAMP)
	$(PY) -m pip freeze --exclude-editable | grep -v -E '^torch==' > $(LOCK)
	@echo "wrote $(LOCK): $$(wc -l < $(LOCK)) pinned packages"

# Headless rendering: EGL (Mesa's llvmpipe on CPU, the driver on GPUs), OSMesa as the fallback.
system-deps:
	@if ldconfig -p | grep -q libEGL.so.1 && ldconfig -p | grep -q libOSMesa.so; then exit 0; fi; \
	if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
		echo "installing EGL/OSMesa libraries (apt-get)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1 libosmesa6 >/dev/null; \
	else echo "note: libEGL/libOSMesa not found and apt-get unavailable; install them for headless rendering"; fi

# Test tiers (pytest markers, pyproject.toml): `make test` the fast tier (configs, the harness, analysis, records,
# bad inputs, one tiny real run; a few minutes), `make test-integration` the tiny real runs of every agent, resume,
# determinism, viewer, campaign, tune and GPU window, `make test-system` the offline bundle, LaTeX, Slurm and
# PostgreSQL; `make test-all` all three. PYTEST_ARGS (e.g. --durations=25) goes to every pytest call. The fast and
# integration tiers run on TEST_WORKERS pytest-xdist workers (one per core; each keeps to one torch thread,
# tests/conftest.py). The system tier: first its `alone` tests in one process (they measure the cores, or train at
# nice 19 on what the others leave idle), then the rest on TEST_WORKERS workers taking each other's queued tests
# (--dist worksteal: they last from seconds to minutes) beside `make test-cluster` (a pytest process of its own:
# one cluster per session); each of the two prints its report whole when it ends.
PYTEST_ARGS ?=
TEST_WORKERS ?= auto
.PHONY: test-integration test-system test-system-workers test-all
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) -m "not integration and not system" $(PYTEST_ARGS)

# --dist worksteal: each worker starts on its own half of the tests in their order (a module's tests, and the run its
# module fixture trains, on one worker: round-robin would train it on both) and takes the other's last queued ones
test-integration: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m integration $(PYTEST_ARGS)

# A part of the tier that selects no test (PYTEST_ARGS=-k ...) passes (CCFDM_NONE_SELECTED_OK, tests/conftest.py);
# each pytest is the recipe's one command, so that a signal to make reaches it.
test-system: $(STAMP)
	CCFDM_NONE_SELECTED_OK=1 $(PY) -m pytest -q -m "system and alone" $(PYTEST_ARGS)
	@$(MAKE) --no-print-directory -j2 --output-sync=target test-system-workers test-cluster

# MAKEFLAGS emptied: the page tests' own `make board` and `make tune-board` are not jobs of this parallel make
test-system-workers: $(STAMP)
	MAKEFLAGS= CCFDM_NONE_SELECTED_OK=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal \
		-m "system and not alone" $(PYTEST_ARGS)

test-all: test test-integration test-system

# The linter (ruff: pyflakes, pycodestyle, bugbear; configured in pyproject.toml). CI runs it on every change.
.PHONY: lint
lint: $(STAMP)
	$(PY) -m ruff check .

# The cluster path on real engines: a one-node Slurm cluster (munge, slurmctld, slurmd) and a PostgreSQL
# server, started in a scratch folder by the tests and stopped again (also when a test fails). The Debian
# packages are installed when missing (as root, with apt-get); where they cannot be, the target says so
# and skips.
CLUSTER_PROGRAMS := munged mungekey slurmctld slurmd sbatch
# make soak [SOAK_ARGS="--kills 100"]   SIGKILL, SIGTERM/SIGINT, a full disk, damaged files, a NaN loss, a killed
#                      study worker and campaign worker, against real tiny runs (about 15 min here); the report:
#                      results/soak/soak-<date>.json (docs/runs.md "Faults, and what survives them")
SOAK_ARGS ?=
.PHONY: soak
soak: $(STAMP)
	$(PY) -m sweeps.operations.soak $(SOAK_ARGS)

.PHONY: test-cluster cluster-deps
cluster-deps:
	@missing=""; for p in $(CLUSTER_PROGRAMS); do command -v $$p >/dev/null || missing="$$missing $$p"; done; \
	ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v initdb >/dev/null || missing="$$missing postgresql"; \
	if [ -z "$$missing" ]; then exit 0; fi; \
	if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
		echo "installing slurm-wlm munge postgresql (apt-get; missing:$$missing)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge postgresql >/dev/null; \
	else echo "cannot install the cluster services (missing:$$missing; needs root and apt-get)"; exit 3; fi

# The shell gives way to pytest (exec), so that a SIGTERM or SIGHUP to make reaches the session that stops the services.
# -m system: the teardown tests beside them (test_cluster_teardown.py, fake daemons) run in the fast tier already.
test-cluster: $(STAMP)
	@$(MAKE) --no-print-directory cluster-deps; rc=$$?; \
	if [ $$rc = 3 ]; then echo "SKIPPED: make test-cluster (Slurm/PostgreSQL not installable here)"; exit 0; fi; \
	[ $$rc = 0 ] || exit $$rc; \
	export CCFDM_CLUSTER_TESTS=1; exec $(PY) -m pytest -q -m system tests/sweeps/cluster $(PYTEST_ARGS)

# A real short run of a pixel agent: sac_pixel on cartpole_swingup under the tiny profile (batch 8, 56-pixel
# frames), 12k env steps. It lands outside results/runs/ so that it never enters the table or the curves.
RUN_DIR ?= results/smoke/sac_pixel-cartpole_swingup-$(shell date +%Y%m%d-%H%M%S)
smoke: $(STAMP)
	$(PY) -m ccfdm.train profile=tiny agent=sac_pixel task=cartpole_swingup seed=1 env_steps=12000 \
		train.eval_every_env_steps=4000 train.eval_episodes=3 train.checkpoint_every_env_steps=4000 \
		run_dir=$(RUN_DIR)

# A first real result in a few minutes (2 min 46 s measured on 2 cores): SAC-state learns cartpole swing-up within 10k env steps; the
# evaluation rows are printed at the end (the run lands outside results/runs, so not in the table).
FIRST_RUN_DIR ?= results/smoke/first-sac_state-cartpole_swingup-$(shell date +%Y%m%d-%H%M%S)
.PHONY: first-run
first-run: $(STAMP)
	$(PY) -m ccfdm.train agent=sac_state task=cartpole_swingup seed=1 env_steps=10000 \
		train.eval_every_env_steps=2000 train.eval_episodes=3 train.checkpoint_every_env_steps=10000 \
		train.progress=false run_dir=$(FIRST_RUN_DIR)
	@echo "evaluation returns (env_step, mean_return) of $(FIRST_RUN_DIR):"
	@cut -d, -f1,3 $(FIRST_RUN_DIR)/eval.csv | column -t -s,

bench: $(STAMP)
	$(PY) -m ccfdm.bench $(BENCH_ARGS)

table: $(STAMP)
	$(PY) -m analysis.table $(TABLE_ARGS)

curves: $(STAMP)
	$(PY) -m analysis.curves $(CURVES_ARGS)

# Any two methods with committed runs under the ledger's rule: results/compare/<X>-vs-<Y>.md (analysis/compare.py).
# TASKS: comma-separated (default: the paper's six); BUDGET: 100k or 500k (default: both); RELATION: beats|matches.
.PHONY: compare
compare: $(STAMP)
	$(PY) -m analysis.compare "$(X)" "$(Y)" --tasks "$(TASKS)" --budget "$(BUDGET)" --relation "$(or $(RELATION),beats)"

# The committed tables and figures are exactly what `make table` and `make curves` make of the committed runs.
RESULT_FILES := table.md table.tex table.csv table_intervals.csv generalization.md generalization.csv ablations.md \
	ablations.csv claims.md claims.csv table_published.csv coverage.csv
.PHONY: check-results
check-results: $(STAMP)
	@tmp=$$(mktemp -d) && mkdir $$tmp/compare && { cp results/compare/*.csv $$tmp/compare/ 2>/dev/null || true; } \
	&& $(PY) -m analysis.table --out $$tmp >/dev/null && $(PY) -m analysis.curves --out $$tmp >/dev/null \
	&& for f in $(RESULT_FILES); do cmp results/$$f $$tmp/$$f || { echo "results/$$f is not what make table writes"; exit 1; }; done \
	&& { [ ! -d results/compare ] || diff -rq results/compare $$tmp/compare; } \
	&& diff -rq results/figures $$tmp/figures && echo "results/: tables and figures match the committed runs" \
	&& $(PY) -m analysis.recordings

# Wheels for an offline node (e.g. a cluster GPU node without network) of Python $(WHEEL_PYTHON).
# torch is left out (GPU nodes bring their own); add it with WHEEL_EXTRA=torch==$(TORCH_VERSION).
WHEEL_PYTHON ?= 3.12
wheelhouse: $(STAMP)
	$(PY) -m sweeps.operations.wheelhouse --python $(WHEEL_PYTHON) --out wheelhouse/py$(WHEEL_PYTHON) $(if $(WHEEL_EXTRA),--with $(WHEEL_EXTRA))

clean-venv:
	rm -rf $(VENV)

# ---- GPU windows ----
# make device-bundle   the offline folder for a GPU machine or cluster node without network (<= 40 MiB, git-ignored):
#                      Python 3.12 wheels of what a CUDA torch image lacks, the GL loader debs, setup.sh; prints its path last
# make gpu-window MINUTES=8 OUT=<dir> [TINY=1] [DEVICE=cuda:0] [WORK=<scratch dir>]
#                      preflight, bench, as many runs at once as the bench found fastest until the deadline, records
#                      packed into OUT (<= 8 files); then, here: python -m sweeps.operations.import_records OUT/records-*.tar.gz
.PHONY: device-bundle gpu-window
device-bundle: $(STAMP)
	@$(PY) -m sweeps.operations.device_bundle --out device-bundle

# The machine of a window has no .venv: there, the image's python3 with the bundle on PYTHONPATH (setup.sh).
WINDOW_PYTHON ?= $(if $(wildcard $(PY)),$(PY),python3)
gpu-window:
	@test -n "$(MINUTES)" -a -n "$(OUT)" || { echo "usage: make gpu-window MINUTES=<n> OUT=<dir> [TINY=1] [DEVICE=cuda:0] [WORK=dir]" >&2; exit 2; }
	$(WINDOW_PYTHON) -m sweeps.operations.gpu_window --minutes $(MINUTES) --out '$(OUT)' $(if $(TINY),--tiny) \
		$(if $(DEVICE),--device $(DEVICE)) $(if $(WORK),--work '$(WORK)')

# ---- sweeps ----
# make reproduce [TASKS=a,b] [METHODS=ccfdm,curl] [SEEDS=1-5] [BUDGET=500000] [JOBS=2] [LAUNCH_ARGS=...]
#   runs the cells of sweeps/paper_grid.yaml with no finished run (resuming partial ones), then `make table`.
# make sweep SWEEP=no_curiosity|no_fdm|similarity|batch_size|all_ablations|paper_grid [same options]
# make tune [TASK=cartpole_swingup] [TRIALS=20] [SEEDS=1] [BUDGET=100000] [STUDY_DIR=...] [STORAGE=url]
#   [WORKERS=1] [TUNE_ARGS=...]; TRIALS=2 SMOKE=1 is a smoke study of two 1000-env-step trials (about 25 s on 2 CPU cores).
.PHONY: reproduce sweep tune
SWEEP ?= paper_grid
SWEEP_OPTS = $(if $(TASKS),--tasks $(TASKS)) $(if $(METHODS),--methods $(METHODS)) $(if $(SEEDS),--seeds $(SEEDS)) \
	$(if $(BUDGET),--budget $(BUDGET)) $(if $(JOBS),--jobs $(JOBS)) $(LAUNCH_ARGS)

reproduce: $(STAMP)
	@$(PY) -m sweeps.launch paper_grid $(SWEEP_OPTS); rc=$$?; \
	if [ $$rc -ne 2 ]; then $(MAKE) --no-print-directory table; fi; exit $$rc  # 2: bad input, nothing ran

sweep: $(STAMP)
	$(PY) -m sweeps.launch $(SWEEP) $(SWEEP_OPTS)

TASK ?= cartpole_swingup
TRIALS ?= 20
tune: $(STAMP)
	$(PY) -m sweeps.tune --task $(TASK) --trials $(TRIALS) $(if $(SEEDS),--seeds $(SEEDS)) \
		$(if $(BUDGET),--budget $(BUDGET)) $(if $(STUDY_DIR),--study-dir $(STUDY_DIR)) \
		$(if $(STORAGE),--storage '$(STORAGE)') $(if $(WORKERS),--workers $(WORKERS)) $(if $(SMOKE),--smoke) $(TUNE_ARGS)

# make tune-board STUDY_DIR=<dir> [STORAGE=url] [DASHBOARD_PORT=8080]
#   optuna-dashboard over the study's own storage (its journal.log, or STORAGE: a PostgreSQL URL with its password)
#   on 127.0.0.1; needs the dashboard extra (pip install -e '.[dashboard]')
DASHBOARD_PORT ?= 8080
.PHONY: tune-board
tune-board: $(STAMP)
	@test -n "$(STUDY_DIR)" || { echo "usage: make tune-board STUDY_DIR=<study dir> [STORAGE=url] [DASHBOARD_PORT=8080]" >&2; exit 2; }
	@$(PY) -m sweeps.tune --board --study-dir '$(STUDY_DIR)' $(if $(STORAGE),--storage '$(STORAGE)') --port $(DASHBOARD_PORT)
# ---- end sweeps ----

# ---- results campaign ----
# make campaign [STORE=dir]         harvest finished runs, then start (or resume) the background worker
#   [ONLY=<task>/<method>/<seed>,...]  this start's plan: only these runs of the queue (then it stops),
#   [WORKERS=n] [THREADS=n]         runs at once, threads of each new run
#                                   (default: the queue section of sweeps/cpu_campaign.yaml)
# make campaign-status [STORE=dir]  per run: status, env step, last evaluation, speed, ETA; machine load
# make campaign-stop [STORE=dir]    the running run checkpoints at its next episode end, then the worker exits
# make campaign-harvest [STORE=dir] copy finished runs' records into results/runs, then table and curves
.PHONY: campaign campaign-status campaign-stop campaign-harvest
CAMPAIGN = $(PY) -m sweeps.operations.campaign $(1) $(if $(STORE),--store '$(STORE)')
campaign: $(STAMP)
	@$(MAKE) --no-print-directory campaign-harvest
	$(call CAMPAIGN,start) $(if $(ONLY),--only '$(ONLY)') $(if $(WORKERS),--workers '$(WORKERS)') \
		$(if $(THREADS),--threads '$(THREADS)')

campaign-status: $(STAMP)
	@$(call CAMPAIGN,status)

campaign-stop: $(STAMP)
	@$(call CAMPAIGN,stop)

campaign-harvest: $(STAMP)
	$(call CAMPAIGN,harvest)
	@$(MAKE) --no-print-directory table curves
# ---- end campaign ----

# ---- TensorBoard ----
# make board-events [RUNS=results/runs]   events for finished and committed runs from their CSV records
# make board [RUNS=results/runs] [PORT=6006]   TensorBoard over the runs on localhost (prints the address)
RUNS ?= results/runs
PORT ?= 6006
.PHONY: board board-events
board-events: $(STAMP)
	$(PY) -m ccfdm.board events '$(RUNS)'

board: $(STAMP)
	$(PY) -m ccfdm.board serve '$(RUNS)' --port $(PORT)
# ---- end TensorBoard ----

# ---- view ----
# make view RUN=<run_dir> [CHECKPOINT=path] [EPISODES=n] [MAX_STEPS=n] [NAME=name] [VIEW_ARGS="--spawn"|"--serve"]
#   plays deterministic evaluation episodes of a run's checkpoint into <run_dir>/rerun/<name>.rrd
#   (python -m ccfdm.view); open the file with `$(VENV)/bin/rerun <file>.rrd`.
.PHONY: view generalize
view: $(STAMP)
	@test -n "$(RUN)" || { echo "usage: make view RUN=<run_dir> [CHECKPOINT=path] [EPISODES=n] [MAX_STEPS=n] [NAME=name] [SETTING=color_hard] [VIEW_ARGS=--spawn|--serve]" >&2; exit 2; }
	$(PY) -m ccfdm.view '$(RUN)' $(if $(CHECKPOINT),--checkpoint '$(CHECKPOINT)') $(if $(EPISODES),--episodes $(EPISODES)) \
		$(if $(MAX_STEPS),--max-steps $(MAX_STEPS)) $(if $(NAME),--name '$(NAME)') $(if $(SETTING),--setting $(SETTING)) $(VIEW_ARGS)

# make generalize RUN=<run_dir> [SETTINGS=clean,color_hard] [EPISODES=n] [CHECKPOINT=path]
#   evaluation episodes of the run's checkpoint under each visual perturbation -> <run_dir>/generalization.csv
generalize: $(STAMP)
	@test -n "$(RUN)" || { echo "usage: make generalize RUN=<run_dir> [SETTINGS=a,b] [EPISODES=n] [CHECKPOINT=path]" >&2; exit 2; }
	$(PY) -m ccfdm.generalize '$(RUN)' $(if $(SETTINGS),--settings $(SETTINGS)) $(if $(EPISODES),--episodes $(EPISODES)) \
		$(if $(CHECKPOINT),--checkpoint '$(CHECKPOINT)')
# ---- end view ----
