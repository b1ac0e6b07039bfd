"""Run ``tdeadrc reproduce`` before the pages are read, for the paper reproduction page.

The page includes the tables, the report and the figures that the run writes, so what the
site shows is what the package computes at the commit it is built from.  A warm run (the
compiled code and the figures cached) takes seconds; the first one compiles the loops.  A
failing run fails the build.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from sphinx.errors import ExtensionError
from sphinx.util import logging

logger = logging.getLogger(__name__)


def _run(app) -> None:
    out = Path(app.config.tdeadrc_reproduce_out)
    if not app.config.tdeadrc_reproduce_run and (out / "results.json").exists():
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "tdeadrc.cli", "reproduce", "--out", str(out),
                           "--quiet"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise ExtensionError(f"tdeadrc reproduce failed (exit {proc.returncode}): "
                             f"{(proc.stderr or proc.stdout).strip()[-2000:]}")
    logger.info(f"tdeadrc reproduce: {time.perf_counter() - start:.1f} s")


def setup(app):
    app.add_config_value("tdeadrc_reproduce_out", "_generated/reproduce", "env")
    app.add_config_value("tdeadrc_reproduce_run", True, "env")
    app.connect("builder-inited", _run)
    return {"parallel_read_safe": True, "version": "1"}
