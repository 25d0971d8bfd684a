"""Post-processing of run folders (dumps, logs, summary.json), never LAMMPS itself.

``clusters``: bonds, N_agg(t), Theta_fr (Eq. 25); ``impact_stats``: per-run statistics
(Sec. III); ``contact_force_pdf``: the PDF of F_n/F_C (Fig. 9); ``snapshots``: the paper's
Fig. 5 and an animated GIF.  The command lines over them are ``analysis/<name>.py``.
"""
