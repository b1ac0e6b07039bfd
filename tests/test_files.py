"""Output files: names from user text stay inside the output folder, modes follow the
umask, temporary files never outlive a write, output folders are checked up front, and
run labels are unique."""

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from tdeadrc.output.files import (
    MAX_NAME,
    OutDirError,
    UnsafeNameError,
    atomic_write,
    check_out_dir,
    out_path,
    remove_tmp_files,
    safe_name,
    write_text,
)
from tdeadrc.scenario.config import ConfigError
from tdeadrc.scenario.load import load_scenario
from tdeadrc.studies.runner import case_label, case_labels, number_label

SRC = str(Path(__file__).resolve().parent.parent / "src")


@pytest.mark.parametrize("name, rule", [
    ("../../escape", "path separator"), ("/etc/passwd", "path separator"),
    ("a\\b", "path separator"), ("..", "start with '.'"), (".hidden", "start with '.'"),
    ("a\0b", "control"), ("tab\there", "control"), ("", "non-empty"),
    ("x" * (MAX_NAME + 1), f"at most {MAX_NAME}"),
])
def test_safe_name_refuses(name, rule):
    with pytest.raises(UnsafeNameError, match=rule) as e:
        safe_name(name, "controller")
    assert str(e.value).startswith(f"controller = {name!r}")


@pytest.mark.parametrize("name", ["TDE-ADRC", "ADRC-DI_output_delay=0.11", "x" * MAX_NAME,
                                  "a b", "ünïcode"])
def test_safe_names_pass_and_stay_inside(tmp_path, name):
    assert safe_name(name) == name
    p = out_path(tmp_path, name, ".csv")
    assert p.parent == tmp_path and p.name == name + ".csv"


def test_out_path_never_leaves_the_folder(tmp_path):
    base = tmp_path / "out"
    for name in ("../x", "/abs/x", "a/../../x", "..", "sub/x"):
        with pytest.raises(UnsafeNameError):
            out_path(base, name, ".csv")
    assert not list(tmp_path.rglob("*.csv"))


def test_controller_name_is_validated_as_a_file_name():
    for bad in ("../../escape", "/abs", ".hidden", "x" * 101):
        with pytest.raises(ConfigError) as e:
            load_scenario("paper-4.1", [f'controllers.0.name="{bad}"'])
        msg = str(e.value)
        assert f"controllers[0].name = {bad!r}" in msg and "file name" in msg
    # the default name (the structure) and ordinary names are accepted
    scn = load_scenario("paper-4.1", ['controllers.0.name="my ADRC (v2)"'])
    assert scn.controllers[0].name == "my ADRC (v2)"
    assert scn.controllers[1].name == "TDE-ADRC"


def test_unvalidated_name_still_cannot_escape(tmp_path):
    # a label made from a name that skipped validation (e.g. model_construct)
    with pytest.raises(UnsafeNameError):
        out_path(tmp_path, case_label("../../escape", {}), ".csv", "run label")


_MODE_SCRIPT = """
import os, sys
os.umask(int(sys.argv[1], 8))
from tdeadrc.output.files import write_text
d = sys.argv[2]
write_text(os.path.join(d, "atomic.txt"), "x")
with open(os.path.join(d, "plain.txt"), "w") as f:
    f.write("x")
"""


@pytest.mark.parametrize("umask, want", [("022", 0o644), ("077", 0o600), ("002", 0o664)])
def test_file_mode_follows_the_umask(tmp_path, umask, want):
    env = {**os.environ, "PYTHONPATH": SRC}
    subprocess.run([sys.executable, "-c", _MODE_SCRIPT, umask, str(tmp_path)], check=True,
                   env=env)
    mode = stat.S_IMODE((tmp_path / "atomic.txt").stat().st_mode)
    # the reference: what the operating system gives a file made by a plain open()
    assert mode == stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode) == want


def test_atomic_write_cleans_up_on_interrupt(tmp_path):
    target = tmp_path / "f.txt"
    write_text(target, "old")

    def writer(f):
        f.write("partial")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, writer)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt"]


def test_remove_tmp_files_only_of_given_processes(tmp_path):
    (tmp_path / "sub").mkdir()
    mine = [tmp_path / ".a.csv.111.abcd.tmp", tmp_path / "sub" / ".b.png.111.x1.tmp"]
    other = [tmp_path / ".a.csv.222.abcd.tmp", tmp_path / "keep.tmp"]
    for f in mine + other:
        f.write_text("")
    assert sorted(remove_tmp_files(tmp_path, [111])) == sorted(mine)
    assert all(f.exists() for f in other) and not any(f.exists() for f in mine)


def test_check_out_dir(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(OutDirError, match="existing file"):
        check_out_dir(f)
    with pytest.raises(OutDirError, match="is a file"):
        check_out_dir(f / "sub" / "deeper")
    with pytest.raises(OutDirError, match="bytes long"):
        check_out_dir(tmp_path / ("n" * 300))
    with pytest.raises(OutDirError, match="empty"):
        check_out_dir("")
    new = tmp_path / "a" / "b"
    assert check_out_dir(new) == new
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # nothing created
    assert check_out_dir(tmp_path) == tmp_path


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_check_out_dir_refuses_a_folder_nobody_can_write():
    # /proc refuses new files even to root, so this holds whoever runs the tests
    with pytest.raises(OutDirError, match="cannot write there"):
        check_out_dir("/proc/tdeadrc-out")


def test_number_labels_are_exact_and_short():
    # the reference: Python's own float parsing reads every label back exactly
    vals = [1.0000001, 1.0000002, 0.1, 0.11, 100.0, 1e-5, 2.5e-7, 1 / 3, 123456789.0]
    labels = [number_label(v) for v in vals]
    assert [float(s) for s in labels] == vals
    assert len(set(labels)) == len(vals)
    assert labels[:5] == ["1.0000001", "1.0000002", "0.1", "0.11", "100"]


def _sweep_scenario(values, names=("TDE-ADRC",)):
    return {"name": "close-values", "simulation": {"t_final": 0.05},
            "plant": {"num": [2.0], "den": [1.0, 3.0, 2.0]},
            "sweep": {"path": "tde.eta", "values": list(values)},
            "controllers": [{"structure": "TDE-ADRC", "name": n, "nlsef": {"omega_c": 2.0},
                             "eso": {"b0": 2.0}} for n in names]}


def test_close_sweep_values_get_their_own_files(tmp_path):
    from tdeadrc.studies.runner import run_scenario

    out = tmp_path / "o"
    run_scenario(_sweep_scenario([1.0000001e-3, 1.0000002e-3]), out_dir=out, quiet=True)
    csvs = sorted(p.name for p in out.glob("*.csv"))
    assert csvs == ["TDE-ADRC_eta=0.0010000001.csv", "TDE-ADRC_eta=0.0010000002.csv"]


def test_colliding_labels_are_refused_before_any_run():
    scn = load_scenario(_sweep_scenario([0.001, 0.001]))
    with pytest.raises(ConfigError, match="appears twice"):
        case_labels(scn)
    scn = load_scenario(_sweep_scenario([0.001], names=("adrc", "ADRC")))
    with pytest.raises(ConfigError, match="letter case"):
        case_labels(scn)


def _zlib_levels(png: bytes) -> set[int]:
    """FLEVEL (RFC 1950: 0 fastest, 1 fast, 2 default, 3 best) of the PNG's image data."""
    import struct
    import zlib

    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    pos, data = 8, b""
    while pos < len(png):
        (n,), kind = struct.unpack(">I", png[pos:pos + 4]), png[pos + 4:pos + 8]
        if kind == b"IDAT":
            data += png[pos + 8:pos + 8 + n]
        pos += 12 + n
    zlib.decompress(data)                 # one whole zlib stream
    return {data[1] >> 6}


def test_saved_png_is_the_drawing_at_a_faster_zlib_level(tmp_path):
    """save_figure writes the pixels matplotlib's own savefig writes (decoded by PIL), at
    zlib level PNG_COMPRESS_LEVEL (FLEVEL 1) instead of the writer's default (FLEVEL 2);
    a caller's pil_kwargs still win."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from PIL import Image

    from tdeadrc.output.files import PNG_COMPRESS_LEVEL, save_figure

    assert 2 <= PNG_COMPRESS_LEVEL <= 5
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot(np.sin(np.linspace(0, 9, 500)), label="sin")
    ax.set_title("t")
    ax.legend()
    try:
        ours = save_figure(fig, tmp_path / "ours.png", dpi=80)
        fig.savefig(tmp_path / "ref.png", dpi=80)
        best = save_figure(fig, tmp_path / "best.png", dpi=80,
                           pil_kwargs={"compress_level": 9})
    finally:
        plt.close(fig)
    ref = tmp_path / "ref.png"
    assert np.array_equal(np.asarray(Image.open(ours)), np.asarray(Image.open(ref)))
    assert _zlib_levels(ours.read_bytes()) == {1}
    assert _zlib_levels(ref.read_bytes()) == {2}
    assert _zlib_levels(best.read_bytes()) == {3}
