"""Interactive tuner in the browser (the optional extra ``tdeadrc[ui]``: Panel on Bokeh).

``tdeadrc ui [SCENARIO]`` serves it (:func:`serve`); :func:`tuner` returns it for a Jupyter
notebook.  The page calls the same public functions as the CLI (:mod:`tdeadrc.ui.session`),
so the page and the CLI cannot disagree.
"""

from __future__ import annotations

from typing import Any


def _need_panel() -> None:
    try:
        import panel  # noqa: F401
    except ModuleNotFoundError:
        raise ModuleNotFoundError("the tuner needs Panel: pip install 'tdeadrc[ui]'") from None


def tuner(scenario: Any, controller: str | None = None, out_dir: Any = "."):
    """The tuner of ``scenario`` as a Panel object (display it in a notebook cell).

    See :func:`tdeadrc.ui.page.tuner`.
    """
    _need_panel()
    from .page import tuner as _tuner

    return _tuner(scenario, controller, out_dir)


def serve(source: Any, **kwargs):
    """Serve the tuner of ``source``; see :func:`tdeadrc.ui.server.serve`."""
    _need_panel()
    from .server import serve as _serve

    return _serve(source, **kwargs)


__all__ = ["serve", "tuner"]
