"""qcar_lib: the tested core of the replication of A. Ahmad (2005), *An Observer Design for
Active Suspension System* (M.Eng. report, Universiti Teknologi Malaysia).

Conventions (state order, sign of the actuator force, SI units) are stated once,
in :mod:`qcar_lib.model.quarter_car`. Every open point of the thesis is a named option in
:mod:`qcar_lib.model.options`.
"""

__version__ = "0.1.0"
