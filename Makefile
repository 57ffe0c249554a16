# Entry point for people and CI. `make help` lists the targets.
# The first target that needs Python builds .venv from environment/requirements.txt.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
KERNEL := python3
STAMP := $(VENV)/.installed
# NBDIR and OUT exist for the tests (a fixture notebook, a scratch output folder)
NBDIR ?= notebooks
OUT ?= $(or $(QCAR_OUTPUT_DIR),$(CURDIR))
NOTEBOOKS := $(sort $(wildcard $(NBDIR)/[0-9A]*.ipynb))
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
RUN := QCAR_OUTPUT_DIR=$(OUT) $(PY) -m qcar_lib.pipeline.run_notebooks
LIB := $(shell find qcar_lib -name "*.py" -not -path "*/__pycache__/*") pyproject.toml

.PHONY: help figures figures-locked test lab bench report clean venv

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
	@mkdir -p $(OUT)/build
	@QCAR_OUTPUT_DIR=$(OUT) exec $(PY) -m qcar_lib.pipeline.run_notebooks --lock $(OUT)/build/.figures.lock $(MAKE) --no-print-directory figures-locked

# under the lock: a second `make figures` waits, then finds the first one's outputs; the lock
# holder (exec'd, so make's SIGTERM reaches it) passes SIGINT/SIGTERM on to every notebook runner
figures-locked:
	@$(RUN) --verify $(NOTEBOOKS)
	@st=0; $(MAKE) --no-print-directory -k -j$(JOBS) $(MANIFESTS) || { st=1; echo "make figures: a notebook failed (see the FAILED lines above); the others' figures and results are kept" >&2; }; \
	$(RUN) --summary $(NOTEBOOKS) || st=1; exit $$st

# threads: numba and BLAS get the same count whatever JOBS is, so that results do not depend on it;
# one each, as two notebooks share 2 cores
ONE_THREAD := NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
$(OUT)/build/manifest/%.json: $(NBDIR)/%.ipynb $(LIB) $(STAMP)
	@$(ONE_THREAD) $(RUN) $< $(OUT)/build/notebooks/$*.ipynb --kernel $(KERNEL) --manifest $@

# --doctest-modules qcar_lib: the docstrings' Examples run too (flags in pyproject.toml)
test: $(STAMP) ## unit tests, the docstring examples, and every notebook under nbmake (quick mode)
	QCAR_QUICK=1 QCAR_OUTPUT_DIR=$(CURDIR)/build/test-output $(PY) -m pytest tests --nbmake notebooks --doctest-modules qcar_lib -q

bench: $(STAMP) ## benchmarks: results/benchmark.json and a table
	$(PY) benchmarks/bench_simulate.py

report: figures ## static HTML site of the executed notebooks and the verdicts: build/site/index.html
	QCAR_OUTPUT_DIR=$(OUT) $(PY) -m qcar_lib.pipeline.website $(OUT)/build/notebooks $(OUT)/build/site

lab: $(STAMP) ## JupyterLab on the notebooks with the python3 kernel of .venv
	$(VENV)/bin/jupyter lab --ServerApp.root_dir=notebooks --MappingKernelManager.default_kernel_name=$(KERNEL) $(if $(filter 0,$(shell id -u)),--allow-root,)

clean: ## remove every generated file (build/, figures/, results/, staging folders), keep .venv
	rm -rf $(OUT)/build $(OUT)/figures $(OUT)/results $(OUT)/.staging-*
