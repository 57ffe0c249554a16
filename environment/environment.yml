# Conda environment for readers who prefer conda; the Makefile uses requirements.txt.
# Same pins as requirements.txt (tests/test_repo.py checks it).
name: qcar
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - numpy=2.4.6
  - scipy=1.17.1
  - control=0.10.2
  - matplotlib=3.11.2
  - jupyterlab=4.6.7
  - ipykernel=7.4.0
  - papermill=2.7.0
  - nbmake=1.5.5
  - nbconvert=7.18.0
  - pytest=9.2.0
  - hypothesis=6.173.2
  - numba=0.68.1
  - dask=2026.11.0
  - distributed=2026.11.0
  - pyarrow=26.0.1
  - jupyter-server-mathjax=0.2.6
  - websocket-client=1.9.2
  # the explorer's controls (notebooks/E1_explorer.ipynb, issue 27)
  - ipywidgets=8.1.9
  # serves the explorer as a web app with no code cells (make explore)
  - voila=0.5.13
  - pip:
      # the article's typesetter (make article): the typst compiler as a Python package (PyPI's
      # typst; conda-forge's typst is the command-line program, not this module), no TeX installation
      - typst==0.15.2
      - -e ..
