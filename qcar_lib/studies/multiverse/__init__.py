"""Appendix A3 (notebook A3_multiverse): the study (``study``), the readings (``readings``) and the
figures (``figures``). The command line is ``python -m qcar_lib.multiverse`` (qcar_lib/multiverse.py)."""
