"""The one base class of every error caused by what the caller asked for.

:class:`InputError` is what ``except tdeadrc.InputError`` catches: an invalid scenario
(:class:`~tdeadrc.scenario.errors.ConfigError`), a valid one that cannot be run as given
(:class:`~tdeadrc.sim.limits.CompileError`, its :class:`~tdeadrc.sim.limits.MemoryLimitError`
and the C exporter's :class:`~tdeadrc.deploy.export_c.ExportError`), a delay off the grid
(:class:`~tdeadrc.blocks.delay.DelayError`), a plant or an expression refused
(:class:`~tdeadrc.plants.nonlinear.PlantError`,
:class:`~tdeadrc.plants.expressions.ExpressionError`), an output folder or file name that
cannot be used (:class:`~tdeadrc.output.files.OutDirError`,
:class:`~tdeadrc.output.files.UnsafeNameError`), a loop without a linear model or margins
(:class:`~tdeadrc.analysis.linmodel.LinearizationError`,
:class:`~tdeadrc.analysis.nyquist.MarginError`) and a sample refused by a deployed
controller's guard (:class:`~tdeadrc.deploy.realtime.BadSampleError`).  The subclasses stay,
so code that catches one of them keeps working; every message is one line (or one line per
problem) naming the field, its value and the rule.

This module is a leaf: every subpackage may import it.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: the message names the offending field, its value and the rule broken."""


__all__ = ["InputError"]
