"""The simulation layer: controllers, observer, the compiled loop, the simulation API, designs, metrics.

Imports only the model layer (qcar_lib/model/). See docs/architecture.md.
"""
