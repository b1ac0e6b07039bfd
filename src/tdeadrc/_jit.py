"""Shared numba settings for every compiled block.

All compiled functions are cached on disk (``cache=True``) so that a second process
re-uses the machine code instead of compiling again.  ``fastmath`` is left off on
purpose: results must be bit-for-bit reproducible and IEEE-exact.
"""

from __future__ import annotations

import numba

#: decorator for scalar/array kernels that are inlined into the closed loop
jit = numba.njit(cache=True, nogil=True)

__all__ = ["jit"]
