# Entry point for people and CI. `make help` lists the targets.
# The first target that needs Python builds .venv from environment/requirements.txt.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
KERNEL := python3
STAMP := $(VENV)/.installed
# a checkout moved or copied after `make venv`: its .venv's kernel and editable install name the old
# folder (make figures stopped in warm_kernels.py with ModuleNotFoundError, or ran the old folder's
# code); environment/venv_home.py says so and the stamp goes, so the venv's install is redone here.
# A linked .venv (another checkout's, on purpose: tests/test_make.py) is left as it is.
ifneq ($(wildcard $(STAMP)),)
_VENV_ELSEWHERE := $(shell test -L $(VENV) || $(PY) -I environment/venv_home.py 2>&1)
ifneq ($(strip $(_VENV_ELSEWHERE)),)
$(info $(_VENV_ELSEWHERE))
$(shell rm -f $(STAMP))
endif
endif
# NBDIR and OUT exist for the tests (a fixture notebook, a scratch output folder)
NBDIR ?= notebooks
# OUT: relative to the checkout by default (`.`), so that no target names the checkout's own path:
# that path may hold spaces and any letter (make splits its words at spaces). Every path a recipe
# gives the shell is quoted.
# a $ in a path given from outside is refused before make expands it: make reads it as a variable
# (QCAR_OUTPUT_DIR='/tmp/a$HOME' became '/tmp/aOME', and `$(shell ...)` ran a command), so every
# target, `make clean`'s rm included, would name another folder
_DOLLAR = $(if $(findstring $$,$(value $(1))),$(error make: $(1) = '$(value $(1))' has a $$, which make reads as a \
  variable and would turn into another path; choose a folder without $$, or run `python -m \
  qcar_lib.pipeline.run_notebooks` directly, which takes any path (docs/side_runs.md)))
$(if $(filter default undefined file override,$(origin OUT)),$(call _DOLLAR,QCAR_OUTPUT_DIR),$(call _DOLLAR,OUT))
$(if $(filter default undefined file override,$(origin NBDIR)),,$(call _DOLLAR,NBDIR))
OUT ?= $(or $(QCAR_OUTPUT_DIR),.)
# ... but make cannot name a target under a folder whose path has a space, a quote, a % or a :
# (its words, its patterns, its rules), nor one with a glob character * ? [ (make's wildcard and
# the shell expand them: OUT='/tmp/x/w*' named every /tmp/x/w... folder): refused here, before any recipe runs
# nor one with = (the sub-make reads a target 'a=b/...' as an assignment), ; or # (a rule's recipe,
# a comment) or a newline or tab (reported as such, not as "a space"), nor one that starts with -
# (OUT=-x: the sub-make read it as its option -x and printed its usage, and mkdir made ./-x)
_HASH := \#
_TAB := $(subst ,,	)
define _NL


endef
_UNSAFE = $(strip $(if $(strip $(1)),,no character) \
  $(if $(findstring $(_NL),$(1)),a newline,$(if $(findstring $(_TAB),$(1)),a tab,$(if $(word 2,$(1)),a space))) \
  $(if $(findstring ',$(1)),a quote ') \
  $(if $(findstring %,$(1)),a %) $(if $(findstring :,$(1)),a :) $(if $(findstring *,$(1)),a *) \
  $(if $(findstring ?,$(1)),a ?) $(if $(findstring [,$(1)),a [) $(if $(findstring =,$(1)),a =) \
  $(if $(findstring ;,$(1)),a ;) $(if $(findstring $(_HASH),$(1)),a $(_HASH)) \
  $(if $(filter -%,$(firstword $(1))),a leading - (make and the shell read it as an option)))
_REFUSE = make: $(1) = '$(subst $(_NL),\n,$(2))' has $(3); make cannot name files under such a path. Choose a folder without \
  spaces, quotes, %, :, *, ?, [, =, ;, $(_HASH) or a leading - (the checkout itself may have them: it is never named), or run \
  `python -m qcar_lib.pipeline.run_notebooks` directly, which takes any path (docs/side_runs.md)
ifneq ($(call _UNSAFE,$(OUT)),)
$(error $(call _REFUSE,$(if $(filter command line,$(origin OUT)),OUT,QCAR_OUTPUT_DIR),$(OUT),$(call _UNSAFE,$(OUT))))
endif
ifneq ($(call _UNSAFE,$(NBDIR)),)
$(error $(call _REFUSE,NBDIR,$(NBDIR),$(call _UNSAFE,$(NBDIR))))
endif
NOTEBOOKS := $(sort $(wildcard $(NBDIR)/[0-9AE]*.ipynb))
# each word in single quotes, so that the shell expands none of them (paths are checked for ' above)
_QUOTED = $(foreach w,$(1),'$(w)')
# a notebook is built when its manifest exists: written last, only after a successful run whose
# every output was published (qcar_lib/pipeline/run_notebooks.py); `--verify` deletes the manifests that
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
# each NAME=VALUE goes to the notebooks that have that option (qcar_lib.pipeline.run_notebooks --reading)
READING ?=
ifneq ($(strip $(READING)),)
ifeq ($(OUT),.)
$(error make: READING = '$(READING)' needs OUT=<a folder>: a run under another reading is a side run, in its own folder, so that the default build is left as it is (docs/side_runs.md))
endif
# ... and not an OUT that resolves to the checkout or its default build (OUT=./, OUT=$PWD, a link):
# run_notebooks refuses it too (the real guard); here it is said before anything runs
_OUT_HOME := $(shell r=$$(pwd -P); o=$$(cd '$(OUT)' 2>/dev/null && pwd -P) || exit 0; case "$$o" in ("$$r"|"$$r"/figures|"$$r"/figures/*|"$$r"/results|"$$r"/results/*|"$$r"/build/notebooks|"$$r"/build/notebooks/*|"$$r"/build/manifest|"$$r"/build/manifest/*) echo "$$o";; esac)
ifneq ($(_OUT_HOME),)
$(error make: OUT = '$(OUT)' resolves to $(_OUT_HOME), the checkout's default build (the checkout, figures/, results/, build/notebooks/ or build/manifest/): a run under READING = '$(READING)' is a side run, in its own folder, e.g. OUT=/tmp/side (docs/side_runs.md))
endif
endif
RUN := QCAR_OUTPUT_DIR='$(OUT)' $(PY) -m qcar_lib.pipeline.run_notebooks $(foreach r,$(READING),--reading '$(r)')
LIB := $(shell find qcar_lib -name "*.py" -not -path "*/__pycache__/*") pyproject.toml
# numba's compiled kernels: one cache folder for every process (two notebooks at a time, the tests
# and their subprocesses), kept by `make clean`; without it numba writes next to the sources, keyed
# on their timestamps, and every fresh clone compiles again. An environment variable, not a make
# word: the checkout's path may hold spaces. WARM: the kernels are compiled once, by
# environment/warm_kernels.py, before any parallel work (docs/performance.md, "The first run")
export NUMBA_CACHE_DIR ?= $(CURDIR)/$(VENV)/numba-cache
WARM := $(VENV)/numba-cache/.warm

.PHONY: help figures figures-locked test check lab explore bench report article docs clean venv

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
	@$(if $(NOTEBOOKS),,echo "make figures: NBDIR = '$(NBDIR)' holds no notebook ([0-9AE]*.ipynb); expected the folder of the notebooks, e.g. NBDIR=notebooks (the default)" >&2; exit 2)
	@case '$(JOBS)' in ''|*[!0-9]*|0*) echo "make figures: JOBS = '$(JOBS)': expected a whole number >= 1 of notebooks at a time, e.g. JOBS=2 (the default)" >&2; exit 2;; esac
	@QCAR_OUTPUT_DIR='$(OUT)' exec $(PY) -m qcar_lib.pipeline.run_notebooks --lock '$(OUT)/build/.figures.lock' '$(MAKE)' --no-print-directory figures-locked

# under the lock: a second `make figures` waits, then finds the first one's outputs; the lock
# holder (exec'd, so make's SIGTERM reaches it) passes SIGINT/SIGTERM on to every notebook runner
figures-locked:
	@$(RUN) --verify $(call _QUOTED,$(NOTEBOOKS))
	@st=0; $(MAKE) --no-print-directory -k -j$(JOBS) $(call _QUOTED,$(MANIFESTS)) || { st=1; echo "make figures: a notebook failed (see the FAILED lines above); the others' figures and results are kept" >&2; }; \
	$(RUN) --summary $(call _QUOTED,$(NOTEBOOKS)) || st=1; exit $$st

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
# TEST_PROCESSES pytest processes share one run (environment/pytest_shards.py: each test file, or
# group of files sharing a session fixture, runs once, in the first process to reach it); the exit
# status is the first failing process's, and every process's output is printed. auto: one per core
# the load average leaves free (docs/performance.md: a second process helps only on a free core)
TEST_PROCESSES ?= auto
PYTEST = $(PY) environment/pytest_shards.py --processes $(TEST_PROCESSES)
test: $(STAMP) $(WARM) ## unit tests, the docstring examples, and every notebook under nbmake (quick mode)
	QCAR_QUICK=1 QCAR_OUTPUT_DIR="$$(pwd)/build/test-output" $(PYTEST) -- $(PYTEST_ARGS) -q

# the fast tier (tests/conftest.py): no subprocess, notebook, cluster or browser; its guard
# (QCAR_TIER=check) fails a test that starts one without the `integration` mark
check: $(STAMP) $(WARM) ## the fast tier (target: a minute): unit tests and the docstring examples, in this process only
	QCAR_TIER=check QCAR_QUICK=1 QCAR_OUTPUT_DIR="$$(pwd)/build/test-output" $(PYTEST) -- tests --doctest-modules qcar_lib -m "not integration" -q

bench: $(STAMP) ## benchmarks: results/benchmark.json and a table
	$(PY) benchmarks/bench_simulate.py
	$(ONE_THREAD) $(PY) benchmarks/bench_explorer.py
	$(ONE_THREAD) $(PY) benchmarks/bench_multiverse.py --docs

# every generated block of the README and docs/ from fresh computations (each block has a test that
# compares it with one); docs/performance.md is make bench's
docs: $(STAMP) ## rewrite the generated blocks of README.md and docs/ (verdicts, controls, options, ...)
	$(ONE_THREAD) $(PY) -m qcar_lib.pipeline.docs_blocks

report: figures ## static HTML site of the executed notebooks and the verdicts: build/site/index.html
	QCAR_OUTPUT_DIR='$(OUT)' $(PY) -m qcar_lib.pipeline.website '$(OUT)/build/notebooks' '$(OUT)/build/site'

article: figures ## the replication article from the results: build/article/article.pdf (+ article.typ, data.json)
	QCAR_OUTPUT_DIR='$(OUT)' $(PY) -m qcar_lib.pipeline.article

lab: $(STAMP) ## JupyterLab on the notebooks with the python3 kernel of .venv
	$(ONE_THREAD) $(VENV)/bin/jupyter lab --ServerApp.root_dir=notebooks --MappingKernelManager.default_kernel_name=$(KERNEL) $(if $(filter 0,$(shell id -u)),--allow-root,)

# the explorer as a web app: Voila runs notebooks/E1_explorer.ipynb in a kernel per visitor and shows
# only its widgets (no code cells); QCAR_EXPLORE=1 keeps the live app from writing figures/ or results/
EXPLORE_PORT ?= 8866
explore: $(STAMP) ## the explorer (notebooks/E1_explorer.ipynb) as a web app (Voila) on http://127.0.0.1:8866, EXPLORE_PORT=N for another
	$(ONE_THREAD) QCAR_EXPLORE=1 $(VENV)/bin/voila notebooks/E1_explorer.ipynb --no-browser --Voila.ip=127.0.0.1 \
		--port=$(EXPLORE_PORT) --strip_sources=True

# OUT elsewhere (QCAR_OUTPUT_DIR may be left set from a side run): only a folder a run of this project
# wrote (it has build/manifest/, build/failed/ or make's build/.figures.lock) is cleaned; another folder's figures/ or results/ are not ours to delete
clean: ## remove every generated file (build/, figures/, results/, staging folders), keep .venv
	@if [ '$(OUT)' != . ] && [ ! -d '$(OUT)/build/manifest' ] && [ ! -e '$(OUT)/build/.figures.lock' ] && [ ! -d '$(OUT)/build/failed' ] && { [ -e '$(OUT)/figures' ] || [ -e '$(OUT)/results' ] || [ -e '$(OUT)/build' ]; }; then \
	  echo "make clean: OUT = '$(OUT)' has figures/, results/ or build/ but no build/manifest/, build/failed/ or build/.figures.lock, so no run of this project wrote it; nothing deleted (delete it yourself if it is a side run's)" >&2; exit 2; fi
	rm -rf '$(OUT)/build' '$(OUT)/figures' '$(OUT)/results' '$(OUT)'/.staging-*
