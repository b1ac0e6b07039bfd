"""The example scripts run and print what they promise."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
# custom_plant_ladrc.py runs in test_user_plants.py, which checks what it prints as well
CORE = ["table1.py", "fig07a.py", "fig01_hysteresis_loop.py"]


@pytest.mark.parametrize("script", CORE)
def test_example_runs(script, tmp_path):
    proc = subprocess.run([sys.executable, str(EXAMPLES / script)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip()
    if script.startswith("fig"):
        assert list(tmp_path.glob("*.png"))
