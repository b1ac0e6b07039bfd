"""Stability analysis: the linearised loop with exact delays (``freqresp``), allmargin-style
margins and the Nyquist count (``margins``), and their check by simulation (``stability``).
Imports sim and below; knows nothing of studies, the paper or the command line.
"""
