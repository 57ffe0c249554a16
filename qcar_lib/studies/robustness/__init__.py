"""Appendix A2 (notebook A2_robustness): the study (``study``) and its figures (``figures``)."""
