"""The ``tdeadrc`` command: one module per command group (``main``: list, run, reproduce;
``margins``; ``batch``: tune and sweep; ``export``: C code).  The only place that parses ``argv``.
"""

from .main import main

__all__ = ["main"]
