"""File output: atomic writes, safe file names, and an up-front check of output folders.

* :func:`atomic_write` (and :func:`write_text`, :func:`write_json`, :func:`save_figure`):
  a file either appears complete or not at all, with the mode a plain ``open`` would give
  (``0o666`` less the umask).
* :func:`safe_name` / :func:`out_path`: every file name built from user text (controller
  names, sweep labels, metric names) goes through these, so no name can write outside
  the output folder.
* :func:`check_out_dir`: refuse an output folder that cannot be written before any
  computing starts.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

from ..errors import InputError

#: longest user text (a controller name) that may become a file name, in characters
MAX_NAME = 100
#: longest file name (before its suffix) made by joining user texts, e.g. a run label;
#: leaves room for the suffix and atomic_write's temporary-name decoration within the
#: usual 255-byte limit
MAX_LABEL = 200


class UnsafeNameError(InputError):
    """User text that cannot be used as a file name inside the output folder."""


class OutDirError(InputError):
    """An output folder that cannot be created or written; the message is the rule broken."""


def name_rule(name: str, max_len: int = MAX_NAME) -> str | None:
    """The rule of :func:`safe_name` that ``name`` breaks, in words, or ``None``."""
    if not isinstance(name, str) or not name:
        return "must be a non-empty text"
    if len(name) > max_len:
        return f"is {len(name)} characters long; at most {max_len} allowed"
    if "/" in name or "\\" in name:
        return "must not contain a path separator (/ or \\)"
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in name):
        return "must not contain NUL or other control characters"
    if name.startswith("."):
        return "must not start with '.'"
    return None


def safe_name(name: str, what: str = "name", max_len: int = MAX_NAME) -> str:
    """``name`` itself, if it is usable as one file name inside a folder.

    The rule: 1 to ``max_len`` (default :data:`MAX_NAME`) characters, no path separator
    (``/`` or ``\\``), no NUL or other control character, and not starting with ``.`` (so
    neither ``..`` nor a hidden file).

    Raises
    ------
    UnsafeNameError
        Naming ``what``, the value and the rule.
    """
    rule = name_rule(name, max_len)
    if rule is not None:
        raise UnsafeNameError(f"{what} = {name!r}: not usable as a file name: {rule}")
    return name


def out_path(out_dir: str | os.PathLike, name: str, suffix: str = "",
             what: str = "name") -> Path:
    """``out_dir / (name + suffix)``, refusing any ``name`` that would leave ``out_dir``.

    ``name`` is user text checked by :func:`safe_name` (or a label made of user texts, so
    up to :data:`MAX_LABEL` characters); ``suffix`` is the program's own (``".csv"``).
    """
    base = Path(out_dir)
    path = base / (safe_name(name, what, MAX_LABEL) + suffix)
    # safe_name already excludes separators and "..": this guards future callers that
    # pass a suffix or name the rules above do not foresee
    if Path(os.path.normpath(path)).parent != Path(os.path.normpath(base)):
        raise UnsafeNameError(f"{what} = {name!r}: would be written outside {str(base)!r}")
    return path


def _name_max(existing: Path) -> int:
    try:
        return int(os.pathconf(existing, "PC_NAME_MAX"))
    except (AttributeError, OSError, ValueError):
        return 255


def _exists(p: Path) -> bool:
    try:
        return p.exists() or p.is_symlink()
    except OSError:  # e.g. a name too long to look up
        return False


def check_out_dir(path: str | os.PathLike) -> Path:
    """Check, without creating anything, that ``path`` can be an output folder.

    The folder may exist (then it must be a writable directory) or not (then its nearest
    existing ancestor must be a writable directory).  No component may be longer than the
    file system allows.  A probe file is created and removed in the folder that would
    receive the first write, so permissions are tested as they are, also for root or on
    read-only mounts.

    Raises
    ------
    OutDirError
        The rule broken, in words (the caller adds which option it was).
    """
    text = os.fspath(path)
    if text == "":
        raise OutDirError("must not be empty")
    if "\0" in text:
        raise OutDirError("must not contain a NUL character")
    p = Path(text)
    # the nearest existing ancestor (or the folder itself)
    probe_dir = p
    while not _exists(probe_dir) and probe_dir.parent != probe_dir:
        probe_dir = probe_dir.parent
    limit = _name_max(probe_dir if _exists(probe_dir) else Path("."))
    for part in p.parts:
        n = len(os.fsencode(part))
        if n > limit:
            raise OutDirError(f"a name in it is {n} bytes long; this file system allows "
                              f"{limit}")
    if not probe_dir.is_dir():
        if probe_dir == p:
            raise OutDirError("is an existing file, not a directory")
        raise OutDirError(f"{str(probe_dir)!r} is a file, so no directory can be made "
                          "under it")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".tdeadrc-probe.", dir=probe_dir)
    except OSError as e:
        where = "" if probe_dir == p else f" (its existing parent {str(probe_dir)!r})"
        raise OutDirError(f"cannot write there{where}: {e.strerror or e}") from None
    os.close(fd)
    os.unlink(tmp)
    return p


def _read_umask() -> int:
    # /proc gives the umask without changing it (thread-safe); elsewhere, set and restore
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def file_mode() -> int:
    """Mode of new files: ``0o666`` less the process' current umask (as ``open`` gives)."""
    return 0o666 & ~_read_umask()


def tmp_pattern(pid: int) -> str:
    """Glob of the temporary files of :func:`atomic_write` made by process ``pid``."""
    return f".*.{pid}.*.tmp"


def atomic_write(path: str | os.PathLike, writer: Callable[[Any], None], binary: bool = False
                 ) -> Path:
    """Write through ``writer(fileobj)`` to a temporary file, then rename it over ``path``.

    The temporary file sits next to ``path`` (``.NAME.PID.RANDOM.tmp``) and is removed on
    any exception, ``KeyboardInterrupt`` included.  The final file gets mode
    ``0o666 & ~umask``, like a file made by ``open``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp",
                               dir=path.parent)
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8",
                                                                          "newline": ""})) as f:
            writer(f)
        # mkstemp makes the file 0600 whatever the umask
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def remove_tmp_files(folder: str | os.PathLike, pids) -> list[Path]:
    """Remove the :func:`atomic_write` temporary files left under ``folder`` by ``pids``.

    For processes that were killed mid-write (a killed process runs no cleanup).
    """
    removed = []
    root = Path(folder)
    if not root.is_dir():
        return removed
    for pid in pids:
        for f in root.rglob(tmp_pattern(pid)):
            try:
                f.unlink()
                removed.append(f)
            except OSError:
                pass
    return removed


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Atomically write ``text`` (UTF-8)."""
    return atomic_write(path, lambda f: f.write(text))


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Atomically write ``obj`` as indented JSON (NaN is refused: use ``None``)."""
    return write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


#: zlib level of the PNG files :func:`save_figure` writes.  The default of the PNG writer
#: (6) spends about 40 ms on one of the reproduction's figures; 3 writes the same pixels
#: in 60 % of that time for some 7 % more bytes (1: 13 % more, no faster; measured on the
#: two dozen figures of ``tdeadrc reproduce``).
PNG_COMPRESS_LEVEL = 3


def save_figure(fig, path: str | os.PathLike, **kwargs) -> Path:
    """Atomically save a matplotlib figure (format from the suffix).

    A PNG is compressed at :data:`PNG_COMPRESS_LEVEL` unless ``pil_kwargs`` says otherwise.
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    if fmt == "png":
        kwargs["pil_kwargs"] = {"compress_level": PNG_COMPRESS_LEVEL,
                                **(kwargs.get("pil_kwargs") or {})}
    return atomic_write(path, lambda f: fig.savefig(f, format=fmt, **kwargs), binary=True)
