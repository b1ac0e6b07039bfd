"""Scenarios: the validated configuration models and their derived defaults (``config``),
loading TOML files and ``--set`` overrides (``load``), writing them back (``toml``), the
warnings about a valid scenario (``checks``), dotted field paths and their aliases
(``fields``) and the shipped scenario files (``shipped/``).  May import
:mod:`tdeadrc.plants` (to build a plant from its description) and nothing of the simulator
or above.
"""
