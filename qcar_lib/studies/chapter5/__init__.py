"""Chapter 5 (notebook 04_simulations): the study (``study``) and its parts: runs, figures, notes,
the replication report, the verdicts page, the controls and the claims over rho."""
