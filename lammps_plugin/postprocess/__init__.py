"""Post-processing of run folders (dumps, logs, summary.json), never LAMMPS itself.

``clusters``: bonds, N_agg(t), Theta_fr (Eq. 25); ``impact_stats``: per-run statistics
(Sec. III).  The command lines over them are ``analysis/clusters.py`` and
``analysis/impact_stats.py``.
"""
