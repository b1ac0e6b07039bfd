"""Serving the tuner: :func:`serve` (``tdeadrc ui``) on a local port.

Binds to ``127.0.0.1`` unless another host is given; ``port = 0`` picks a free port.  Each
browser tab gets its own :class:`~tdeadrc.ui.page.Tuner`; a tab may name another shipped
scenario in its address (``?scenario=paper-4.4``), never a file (a page must not read files
the command line did not name).
"""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Any, Callable

import panel as pn

from ..scenario.load import shipped_names
from .page import Tuner


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def app(source: Any, out_dir: Path, controller: str | None = None,
        error_line: Callable[[BaseException], str] | None = None):
    """The function Panel calls for each new tab."""

    def page():
        src, ctrl = source, controller
        arg = pn.state.session_args.get("scenario") if pn.state.session_args else None
        if arg:
            name = arg[0].decode("utf-8", "replace")
            if name in shipped_names():
                src, ctrl = name, None
        ctrl_arg = pn.state.session_args.get("controller") if pn.state.session_args else None
        if ctrl_arg:
            ctrl = ctrl_arg[0].decode("utf-8", "replace")
        try:
            t = Tuner(src, out_dir, ctrl, error_line)
        except KeyError as e:  # an unknown controller named in the address
            t = Tuner(src, out_dir, None, error_line)
            t.load_error = str(e)
        pn.state.cache.setdefault("tuners", []).append(t)
        return t.panel()

    return page


def serve(source: Any, *, host: str = "127.0.0.1", port: int = 0, open_browser: bool = False,
          out_dir: str | Path = ".", controller: str | None = None,
          error_line: Callable[[BaseException], str] | None = None, threaded: bool = False,
          announce: Callable[[str], None] | None = None):
    """Serve the tuner of ``source``.

    Parameters
    ----------
    source : str, Path, mapping or Scenario
    host : str
        Address to bind (default loopback only).
    port : int
        TCP port; 0 picks a free one.
    open_browser : bool
        Open the page in the default browser.
    out_dir : path
        Folder that saves and exports go into.
    threaded : bool
        Run the server in a thread and return it (``.stop()`` ends it); otherwise block.
    announce : callable, optional
        Receives the line giving the address (printed by the CLI).

    Returns
    -------
    (server, url)
    """
    from ..sim.executor import single_blas_thread

    single_blas_thread()  # as every CLI command runs
    port = port or free_port(host if host not in ("0.0.0.0", "") else "127.0.0.1")
    shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
    url = f"http://{shown}:{port}/"
    origins = [f"{shown}:{port}", f"localhost:{port}", f"127.0.0.1:{port}"]
    if host not in ("127.0.0.1", "localhost", shown):
        origins.append(f"{host}:{port}")
    if announce is not None:
        announce(url)
    server = pn.serve({"/": app(source, Path(out_dir), controller, error_line)}, port=port,
                      address=host, websocket_origin=origins if host in (
                          "127.0.0.1", "localhost") else "*", show=open_browser,
                      threaded=threaded, title="tdeadrc tuner", verbose=False,
                      start=True)
    return server, url


__all__ = ["app", "free_port", "serve"]
