"""The pipeline: notebook parameters, the notebook runner behind ``make figures`` and the static site.

The top layer: may import every layer below. See docs/architecture.md.
"""
