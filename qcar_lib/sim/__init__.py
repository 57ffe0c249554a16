"""The simulation layer: controllers, observer, the compiled loop, the simulation API, designs, metrics.

Imports only :mod:`qcar_lib.model` (qcar_lib/model/). See docs/architecture.md.
"""
