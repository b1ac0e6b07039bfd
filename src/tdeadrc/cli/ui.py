"""``tdeadrc ui``: the interactive tuner in the browser (:mod:`tdeadrc.ui`).

``tdeadrc ui [SCENARIO] [--controller NAME] [--host H] [--port P] [--open] [--out DIR]``
serves the page on ``127.0.0.1`` and a free port unless told otherwise, prints its address
(and, with ``--host``, that it listens beyond this machine), and runs until Ctrl-C.  Saves
and exports go into ``--out`` (default the working directory) and nowhere else.  A scenario
that does not load is reported on one line here and on the page.
"""

from __future__ import annotations

import sys

from .main import UsageError, _one_line


def register(subparsers) -> None:
    """Add the ``ui`` sub-command to ``subparsers``."""
    p = subparsers.add_parser("ui", help="interactive tuner in the browser (needs the "
                                         "extra tdeadrc[ui])")
    p.add_argument("scenario", nargs="?", default="dc-motor",
                   help="scenario TOML file or shipped name (default: dc-motor)")
    p.add_argument("--controller", metavar="NAME", help="controller shown first")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=0, help="TCP port (default: a free one)")
    p.add_argument("--open", dest="open_browser", action="store_true",
                   help="open the page in the default browser")
    p.add_argument("--out", default=".", help="folder for saved TOML and exported C "
                                              "(default: the working directory)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Handle ``tdeadrc ui``."""
    from ..output.files import OutDirError, check_out_dir

    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port = {args.port}: must be between 0 and 65535")
    try:
        check_out_dir(args.out)
    except OutDirError as e:
        raise UsageError(f"--out = {args.out!r}: {e}") from None
    try:
        import panel  # noqa: F401
    except ModuleNotFoundError:
        raise UsageError("the tuner needs Panel: pip install 'tdeadrc[ui]'") from None
    from ..scenario.config import ConfigError
    from ..scenario.load import load_scenario
    from ..ui.server import serve

    def error_line(e: BaseException) -> str:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        return f"tdeadrc ui: error: {_one_line(msg)}"

    try:
        load_scenario(args.scenario)
    except (ConfigError, OSError, ValueError) as e:
        # said here and on the page, which still opens so the user sees it there too
        print(error_line(e), file=sys.stderr, flush=True)

    def announce(url: str) -> None:
        print(f"tdeadrc ui: serving {args.scenario} at {url} (Ctrl-C stops)", flush=True)
        if args.host not in ("127.0.0.1", "localhost"):
            print(f"tdeadrc ui: listening on {args.host}: reachable from other machines",
                  flush=True)

    serve(args.scenario, host=args.host, port=args.port, open_browser=args.open_browser,
          out_dir=args.out, controller=args.controller, error_line=error_line,
          announce=announce)
    return 0
