"""``python -m tdeadrc.cli``: the ``tdeadrc`` command."""

from .main import main

raise SystemExit(main())
