# Entry point for people and CI. `make help` lists the targets.
# The first target that needs Python builds .venv from environment/requirements.txt.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
KERNEL := python3
STAMP := $(VENV)/.installed
NOTEBOOKS := $(sort $(wildcard notebooks/[0-9A]*.ipynb))
ALL_EXECUTED := $(patsubst notebooks/%.ipynb,build/notebooks/%.ipynb,$(NOTEBOOKS))
# the longest notebooks start first, so that two at a time finish soonest
LONGEST := $(filter %A1_tuning.ipynb %04_simulations.ipynb %A2_robustness.ipynb,$(ALL_EXECUTED))
EXECUTED := $(LONGEST) $(filter-out $(LONGEST),$(ALL_EXECUTED))
# notebooks run two at a time (2 cores); `make figures JOBS=1` runs them one by one
JOBS ?= 2
LIB := $(wildcard qcar_lib/*.py) pyproject.toml

.PHONY: help figures test lab bench report clean venv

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

figures: $(STAMP) ## execute every notebook (only those whose inputs changed): figures/, results/
	@$(MAKE) --no-print-directory -k -j$(JOBS) $(EXECUTED) || { echo "make figures: a notebook failed (see above); the others' figures and results are kept" >&2; exit 1; }
	@echo "figures: $$(ls figures/*.png 2>/dev/null | wc -l) PNG files in figures/, results in results/"

# two notebooks at a time each get one thread for numba and BLAS (no oversubscription of 2 cores)
ONE_THREAD := NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
build/notebooks/%.ipynb: notebooks/%.ipynb $(LIB) $(STAMP)
	@$(if $(filter-out 1,$(JOBS)),$(ONE_THREAD) ,)$(PY) -m qcar_lib.run_notebooks $< $@ --kernel $(KERNEL)

test: $(STAMP) ## unit tests and every notebook under nbmake (quick mode)
	QCAR_QUICK=1 QCAR_OUTPUT_DIR=$(CURDIR)/build/test-output $(PY) -m pytest tests --nbmake notebooks -q

bench: $(STAMP) ## benchmarks: results/benchmark.json and a table
	$(PY) benchmarks/bench_simulate.py

report: figures ## static HTML site of the executed notebooks and the verdicts: build/site/index.html
	$(PY) -m qcar_lib.site build/notebooks build/site

lab: $(STAMP) ## JupyterLab on the notebooks with the qcar kernel
	$(VENV)/bin/jupyter lab --ServerApp.root_dir=notebooks --MappingKernelManager.default_kernel_name=$(KERNEL) $(if $(filter 0,$(shell id -u)),--allow-root,)

clean: ## remove every generated file (build/, figures/, results/), keep .venv
	rm -rf build figures results
