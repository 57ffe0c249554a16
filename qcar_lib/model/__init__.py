"""The model layer: the quarter car, its roads and the thesis's readings (no import from any other layer).

See docs/architecture.md for the layers and what each module holds.
"""
