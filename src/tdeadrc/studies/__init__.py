"""Studies built on many runs: controller tuning (``tune``), factorial sweeps (``sweep``)
and the runs of one scenario with their outputs (``runner``).  Imports sim, analysis and
below; knows nothing of the paper or the command line.
"""
