"""The seed paper (Nahri et al., Machines 2024): its published numbers (``tables``), and
``reproduce``, which re-runs its experiments and writes the tables, figures and report.
May import everything but the command line.
"""
