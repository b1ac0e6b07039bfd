"""Simulation: the compiled closed loop (``loop``), configuration to kernel arrays
(``build``), single runs and their :class:`~tdeadrc.sim.timeresp.Result` (``timeresp``),
performance indices (``metrics``), parallel batches (``batch``) and where batches run, this
machine or a Dask cluster (``executor``).  Imports blocks, plants, scenario and output;
knows nothing of analysis, studies, the paper or the command line.
"""
