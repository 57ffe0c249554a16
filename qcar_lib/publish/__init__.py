"""The publishing layer: atomic writes of results/ and figures/, provenance, figure style, markdown tables, schematics.

Imports only the model and simulation layers. See docs/architecture.md.
"""
