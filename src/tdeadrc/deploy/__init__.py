"""Deployment: the controller outside the simulator.

:mod:`~tdeadrc.deploy.realtime` (one sample per call, with the bad-input guard),
:mod:`~tdeadrc.deploy.export` (linear controllers as discrete state-space models) and
:mod:`~tdeadrc.deploy.export_c` with its templates in ``c_templates/`` (the controller as
C99 source).  Each runs the simulator's own controller step (:mod:`tdeadrc.sim.controller`),
so this subpackage sits above :mod:`tdeadrc.sim` and below the analyses and studies.
The public names are ``tdeadrc.realtime``, ``tdeadrc.RealTimeController``,
``tdeadrc.export_c`` and the module ``tdeadrc.export``.
"""
