"""Plant models: LTI realisations with their exact zero-order-hold discretisation and
segment schedules (``lti``).  Plants may import :mod:`tdeadrc.blocks` (delays, linear
algebra) and nothing of the simulator, the analysis or the command line.
"""
