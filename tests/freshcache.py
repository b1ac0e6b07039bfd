"""Helper of the warm-up tests: code run in a fresh compiled-code cache, then a probe run
in another process on the same cache, whose last printed line is JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any


def warm_then_probe(cache: Path, warm: str, probe: str) -> Any:
    """Run ``warm`` in one process and ``probe`` in a later one, both on the compiled-code
    cache ``cache`` (empty at first); the JSON of the probe's last line of output."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    subprocess.run([sys.executable, "-c", warm], env=env, check=True, timeout=900)
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(probe)], env=env, check=True,
                         timeout=900, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])
