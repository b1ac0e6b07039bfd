"""``tdeadrc.export``: the public name of :mod:`tdeadrc.deploy.export`.

``from tdeadrc.export import to_statespace`` and ``tdeadrc.export.to_statespace`` both
reach the one module :mod:`tdeadrc.deploy.export` (this file puts it in its own place in
``sys.modules``, so there is no second copy of anything).
"""

import sys

from .deploy import export as _export

sys.modules[__name__] = _export
