"""Scenarios: the validated configuration models (``config``), loading TOML files and
``--set`` overrides (``load``), dotted field paths and their aliases (``fields``) and the
shipped scenario files (``shipped/``).  May import :mod:`tdeadrc.plants` (to build a plant
from its description) and nothing of the simulator or above.
"""
