"""The studies: one module (or subpackage) per notebook, each computing what its notebook shows.

Imports the model, simulation and publishing layers. See docs/architecture.md.
"""
