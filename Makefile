# Every target sets up what it needs on first use; `make install` does only the set-up.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The same pin gives the local CPU build on the project's CPU machines and PyPI's CUDA build on a GPU box.
TORCH_VERSION ?= 2.13.0
export MPLBACKEND ?= Agg

.PHONY: install system-deps test smoke bench table curves wheelhouse clean-venv

install: $(STAMP)

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory system-deps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "torch==$(TORCH_VERSION)"
	$(PY) -m pip install -q -e ".[test]"
	touch $(STAMP)

# Headless rendering: EGL (Mesa's llvmpipe on CPU, the driver on GPUs), OSMesa as the fallback.
system-deps:
	@if ldconfig -p | grep -q libEGL.so.1 && ldconfig -p | grep -q libOSMesa.so; then exit 0; fi; \
	if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
		echo "installing EGL/OSMesa libraries (apt-get)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1 libosmesa6 >/dev/null; \
	else echo "note: libEGL/libOSMesa not found and apt-get unavailable; install them for headless rendering"; fi

test: $(STAMP)
	$(PY) -m pytest -q

# A real short run (sac_pixel, cartpole_swingup, small batch): about 5 minutes on 2 CPU cores.
RUN_DIR ?= results/runs/smoke/sac_pixel-cartpole_swingup-$(shell date +%Y%m%d-%H%M%S)
smoke: $(STAMP)
	$(PY) -m ccfdm.train agent=sac_pixel task=cartpole_swingup seed=1 env_steps=4000 \
		agent.batch_size=32 train.warmup_agent_steps=250 train.eval_every_env_steps=2000 \
		train.eval_episodes=2 train.checkpoint_every_env_steps=2000 train.log_every_updates=50 \
		run_dir=$(RUN_DIR)

bench: $(STAMP)
	$(PY) -m ccfdm.bench $(BENCH_ARGS)

table: $(STAMP)
	$(PY) -m analysis.table $(TABLE_ARGS)

curves: $(STAMP)
	$(PY) -m analysis.curves $(CURVES_ARGS)

# Wheels for an offline node (e.g. a cluster GPU node without network) of Python $(WHEEL_PYTHON).
# torch is left out: GPU nodes bring their own; add it with WHEEL_EXTRA=torch==$(TORCH_VERSION).
WHEEL_PYTHON ?= 3.12
WHEEL_PLATFORM ?= manylinux2014_x86_64
wheelhouse: $(STAMP)
	mkdir -p wheelhouse/py$(WHEEL_PYTHON)
	$(PY) -m pip wheel -q --no-deps -w wheelhouse/py$(WHEEL_PYTHON) .
	grep -v -E '^(torch|ccfdm-suite)==' <($(PY) -m pip freeze --exclude-editable) > wheelhouse/py$(WHEEL_PYTHON)/requirements.txt
	$(PY) -m pip download -q -d wheelhouse/py$(WHEEL_PYTHON) --only-binary=:all: \
		--python-version $(WHEEL_PYTHON) --platform $(WHEEL_PLATFORM) --platform manylinux_2_17_x86_64 \
		--platform manylinux_2_28_x86_64 --platform any \
		-r wheelhouse/py$(WHEEL_PYTHON)/requirements.txt $(WHEEL_EXTRA)
	@echo "offline install: pip install --no-index --find-links wheelhouse/py$(WHEEL_PYTHON) -r wheelhouse/py$(WHEEL_PYTHON)/requirements.txt && pip install --no-index --no-deps wheelhouse/py$(WHEEL_PYTHON)/ccfdm_suite-*.whl"

clean-venv:
	rm -rf $(VENV)
