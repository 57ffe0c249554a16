# Entry point for people and CI. `make help` lists the targets.
# The first target that needs Python builds .venv from environment/requirements.txt.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
KERNEL := python3
STAMP := $(VENV)/.installed
# NBDIR and OUT exist for the tests (a fixture notebook, a scratch output folder)
NBDIR ?= notebooks
# OUT: relative to the checkout by default (`.`), so that no target names the checkout's own path:
# that path may hold spaces and any letter (make splits its words at spaces). Every path a recipe
# gives the shell is quoted.
OUT ?= $(or $(QCAR_OUTPUT_DIR),.)
# ... but make cannot name a target under a folder whose path has a space, a quote, a % or a :
# (its words, its patterns, its rules): refused here, before any recipe runs
_UNSAFE = $(strip $(if $(strip $(1)),,no character) $(if $(word 2,$(1)),a space) $(if $(findstring ',$(1)),a quote ') \
  $(if $(findstring %,$(1)),a %) $(if $(findstring :,$(1)),a :))
_REFUSE = make: $(1) = '$(2)' has $(3); make cannot name files under such a path. Choose a folder without \
  spaces, quotes, % or : (the checkout itself may have them: it is never named), or run \
  `python -m qcar_lib.run_notebooks` directly, which takes any path (docs/side_runs.md)
ifneq ($(call _UNSAFE,$(OUT)),)
$(error $(call _REFUSE,$(if $(filter command line,$(origin OUT)),OUT,QCAR_OUTPUT_DIR),$(OUT),$(call _UNSAFE,$(OUT))))
endif
ifneq ($(call _UNSAFE,$(NBDIR)),)
$(error $(call _REFUSE,NBDIR,$(NBDIR),$(call _UNSAFE,$(NBDIR))))
endif
NOTEBOOKS := $(sort $(wildcard $(NBDIR)/[0-9A]*.ipynb))
# a notebook is built when its manifest exists: written last, only after a successful run whose
# every output was published (qcar_lib/run_notebooks.py); `--verify` deletes the manifests that
# no longer match what is on disk, so make reruns those notebooks
ALL_MANIFESTS := $(patsubst $(NBDIR)/%.ipynb,$(OUT)/build/manifest/%.json,$(NOTEBOOKS))
# the longest notebooks start first, longest first (as `make bench` measures them: README, "Where
# `make figures` spends its time"), so that two at a time finish soonest; foreach keeps this order
LONGEST_FIRST := 04_simulations A2_robustness A3_multiverse A1_tuning
LONGEST := $(foreach s,$(LONGEST_FIRST),$(filter %/$(s).json,$(ALL_MANIFESTS)))
MANIFESTS := $(LONGEST) $(filter-out $(LONGEST),$(ALL_MANIFESTS))
# notebooks run two at a time (2 cores); `make figures JOBS=1` runs them one by one
JOBS ?= 2
# READING: every notebook under another reading, a side run in its own folder (docs/side_runs.md):
#   make report OUT=/tmp/side READING="k_sign=lqr disturbance_estimate=none"
# each NAME=VALUE goes to the notebooks that have that option (qcar_lib.run_notebooks --reading)
READING ?=
ifneq ($(strip $(READING)),)
ifeq ($(OUT),.)
$(error make: READING = '$(READING)' needs OUT=<a folder>: a run under another reading is a side run, in its own folder, so that the default build is left as it is (docs/side_runs.md))
endif
endif
RUN := QCAR_OUTPUT_DIR='$(OUT)' $(PY) -m qcar_lib.run_notebooks $(foreach r,$(READING),--reading '$(r)')
LIB := $(wildcard qcar_lib/*.py) pyproject.toml
# numba's compiled kernels: one cache folder for every process (two notebooks at a time, the tests
# and their subprocesses), kept by `make clean`; without it numba writes next to the sources, keyed
# on their timestamps, and every fresh clone compiles again. An environment variable, not a make
# word: the checkout's path may hold spaces. WARM: the kernels are compiled once, by
# environment/warm_kernels.py, before any parallel work (docs/performance.md, "The first run")
export NUMBA_CACHE_DIR ?= $(CURDIR)/$(VENV)/numba-cache
WARM := $(VENV)/numba-cache/.warm

.PHONY: help figures figures-locked test check lab bench report clean venv

help: ## list the targets
	@grep -E '^[a-z]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-8s %s\n", $$1, $$2}'

venv: $(STAMP) ## build .venv (pinned packages, qcar_lib editable, Jupyter kernel)

$(STAMP): environment/requirements.txt pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r environment/requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name $(KERNEL) --display-name "Python 3 (ipykernel)" >/dev/null
	@touch $@

figures: $(STAMP) ## execute the notebooks whose outputs are missing, changed or stale: figures/, results/
	@QCAR_OUTPUT_DIR='$(OUT)' exec $(PY) -m qcar_lib.run_notebooks --lock '$(OUT)/build/.figures.lock' '$(MAKE)' --no-print-directory figures-locked

# under the lock: a second `make figures` waits, then finds the first one's outputs; the lock
# holder (exec'd, so make's SIGTERM reaches it) passes SIGINT/SIGTERM on to every notebook runner
figures-locked:
	@$(RUN) --verify $(NOTEBOOKS)
	@st=0; $(MAKE) --no-print-directory -k -j$(JOBS) $(MANIFESTS) || { st=1; echo "make figures: a notebook failed (see the FAILED lines above); the others' figures and results are kept" >&2; }; \
	$(RUN) --summary $(NOTEBOOKS) || st=1; exit $$st

# threads: numba and BLAS get the same count whatever JOBS is, so that results do not depend on it;
# one each, as two notebooks share 2 cores
ONE_THREAD := NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
$(OUT)/build/manifest/%.json: $(NBDIR)/%.ipynb $(LIB) $(STAMP) | $(WARM)
	@$(ONE_THREAD) $(RUN) '$<' '$(OUT)/build/notebooks/$*.ipynb' --kernel $(KERNEL) --manifest '$@'

# order-only for the notebooks (a new stamp does not make them stale); redone when qcar_lib changes
$(WARM): $(LIB) $(STAMP)
	@mkdir -p '$(@D)'
	@$(PY) environment/warm_kernels.py
	@touch '$@'

# --doctest-modules qcar_lib: the docstrings' Examples run too (flags in pyproject.toml); PYTEST_ARGS
# is for tests of the Makefile itself (tests/test_make.py)
PYTEST_ARGS ?= tests --nbmake notebooks --doctest-modules qcar_lib
test: $(STAMP) $(WARM) ## unit tests, the docstring examples, and every notebook under nbmake (quick mode)
	QCAR_QUICK=1 QCAR_OUTPUT_DIR="$$(pwd)/build/test-output" $(PY) -m pytest $(PYTEST_ARGS) -q

# the fast tier (tests/conftest.py): no subprocess, notebook, cluster or browser; its guard
# (QCAR_TIER=check) fails a test that starts one without the `integration` mark
check: $(STAMP) $(WARM) ## the fast tier (target: a minute): unit tests and the docstring examples, in this process only
	QCAR_TIER=check QCAR_QUICK=1 QCAR_OUTPUT_DIR="$$(pwd)/build/test-output" $(PY) -m pytest tests --doctest-modules qcar_lib -m "not integration" -q

bench: $(STAMP) ## benchmarks: results/benchmark.json and a table
	$(PY) benchmarks/bench_simulate.py

report: figures ## static HTML site of the executed notebooks and the verdicts: build/site/index.html
	QCAR_OUTPUT_DIR='$(OUT)' $(PY) -m qcar_lib.website '$(OUT)/build/notebooks' '$(OUT)/build/site'

lab: $(STAMP) ## JupyterLab on the notebooks with the python3 kernel of .venv
	$(VENV)/bin/jupyter lab --ServerApp.root_dir=notebooks --MappingKernelManager.default_kernel_name=$(KERNEL) $(if $(filter 0,$(shell id -u)),--allow-root,)

clean: ## remove every generated file (build/, figures/, results/, staging folders), keep .venv
	rm -rf '$(OUT)/build' '$(OUT)/figures' '$(OUT)/results' '$(OUT)'/.staging-*
