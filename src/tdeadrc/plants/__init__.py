"""Plant models: LTI realisations with their exact zero-order-hold discretisation and
segment schedules (``lti``), and nonlinear models given as text expressions, parsed safely
into sympy with exact Jacobians and generated compiled code (``expressions``).  Plants may
import :mod:`tdeadrc.blocks` (delays, linear algebra) and nothing of the simulator, the
analysis or the command line.
"""
