"""Command-line interface: ``tdeadrc <command> ...``.

Core commands live here (``list``, ``show``, ``run``, ``reproduce``); analysis commands
register themselves through the ``register(subparsers)`` function of the modules named in
:data:`EXTENSIONS`, each of which adds one sub-parser whose ``func`` attribute handles it.
Warnings are printed once each, on one line (``warning: <category>: <message>``).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import signal
import sys
import threading
import warnings
from pathlib import Path

# Only light modules here: the parser (``--help``, ``--version``, a usage error) must not
# load numpy, numba, pydantic and the rest; each command imports what it needs when it runs.
from ..errors import InputError
from ..output.files import OutDirError, UnsafeNameError, check_out_dir

#: modules that add sub-commands (each defines ``register(subparsers)``)
EXTENSIONS: tuple[str, ...] = ("tdeadrc.cli.margins", "tdeadrc.cli.batch", "tdeadrc.cli.fopdt",
                               "tdeadrc.cli.compare", "tdeadrc.cli.export", "tdeadrc.cli.ui")

#: exit status of a run stopped by Ctrl-C (SIGINT) or by SIGTERM (128 + signal number)
EXIT_INTERRUPTED = {signal.SIGINT: 130, signal.SIGTERM: 143}


class UsageError(Exception):
    """Bad command-line input: printed as one message, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (no usage block) and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def count(text: str) -> int:
    """argparse type of a count option: a whole number >= 1 (0 is not "the default")."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a whole number >= 1")
    return n


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file or shipped name (see `tdeadrc list`)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a field, e.g. --set controllers.TDE-ADRC.tde.eta=0.01")


def _cmd_list(args) -> int:
    from ..scenario.load import describe_shipped

    rows = describe_shipped()
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return 0


def _cmd_show(args) -> int:
    from ..scenario.load import load_scenario
    from ..scenario.toml import scenario_toml

    print(scenario_toml(load_scenario(args.scenario, args.overrides)), end="")
    return 0


def _cmd_run(args) -> int:
    from ..studies.runner import run_scenario

    out = Path(args.out) if args.out else None
    written: list[Path] = []
    summary = run_scenario(args.scenario, args.overrides, out_dir=out,
                           quiet=args.json, controllers=args.controllers, written=written)
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
    # on stderr, so that --json's output stays one JSON document
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_reproduce(args) -> int:
    from ..paper.reproduce import reproduce

    reproduce(Path(args.out), quiet=args.quiet, jobs=args.jobs)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="tdeadrc", description="ADRC with time-delay estimation for time-delay "
                                    "nonlinear systems (Nahri et al., Machines 2024)")
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"tdeadrc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list the shipped scenarios")
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("show", help="print a scenario as it will run, as TOML: every default "
                                    "filled in, derived values marked")
    _add_scenario_args(p)
    p.set_defaults(func=_cmd_show)

    p = sub.add_parser("run", help="simulate one scenario")
    _add_scenario_args(p)
    p.add_argument("--json", action="store_true",
                   help="print each controller's metrics and stability as JSON")
    p.add_argument("--out", help="write time series (CSV), metrics (JSON) and a figure here")
    p.add_argument("--controller", dest="controllers", action="append", default=[],
                   metavar="NAME", help="run only this controller (repeatable; default: all)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("reproduce", help="re-run every experiment of the paper: tables, "
                                         "figures and report")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--jobs", type=count, default=None,
                   help="processes to use (default: CPUs, at most 3; 1: all in one process)")
    p.set_defaults(func=_cmd_reproduce)

    for mod in EXTENSIONS:
        importlib.import_module(mod).register(sub)
    return parser


#: commands that write into ``--out`` (checked before any computing)
WRITES_OUT = ("run", "reproduce", "tune", "sweep", "margins", "compare", "export")


def _check_out(args) -> None:
    out = getattr(args, "out", None)
    if args.command not in WRITES_OUT or out is None:
        return
    try:
        check_out_dir(out)
    except OutDirError as e:
        raise UsageError(f"--out = {out!r}: {e}") from None


def _one_line(msg: str) -> str:
    """A message with a heading and one problem (a ConfigError) on one line."""
    lines = [ln.strip() for ln in str(msg).splitlines() if ln.strip()]
    if len(lines) == 2 and lines[0].endswith(":"):
        return f"{lines[0]} {lines[1]}"
    return "\n  ".join(lines) if len(lines) > 2 else " ".join(lines)


def _show_warning(seen: set):
    """A ``warnings.showwarning`` printing ``warning: Category: message`` on one line.

    No source line is echoed, and a warning is shown once per run: a
    :class:`~tdeadrc.blocks.delay.RoundedDelayWarning` once per field (a batch rounds the
    same field once per parameter set), any other once per text.
    """
    def show(message, category, filename, lineno, file=None, line=None):
        field = getattr(message, "field", None)
        key = (category, field if field is not None else str(message))
        if key in seen:
            return
        seen.add(key)
        text = " ".join(str(message).split())
        if field is not None:
            text += f"; further roundings of {field} in this run are not reported"
        print(f"warning: {category.__name__}: {text}", file=file or sys.stderr, flush=True)

    return show


#: seconds the clean-up after Ctrl-C or SIGTERM may take before the process exits anyway
GRACE_S = 15.0


@contextlib.contextmanager
def _signals(caught: list, where: str):
    """SIGTERM raises KeyboardInterrupt, like Ctrl-C, so every command cleans up the same
    way (temporary files removed, worker processes ended).

    A KeyboardInterrupt is raised only once: a second signal does not break off that
    clean-up with a traceback but ends the process at once, and so does the end of
    :data:`GRACE_S` (see :func:`_deadline`).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_signal(signum, frame):
        if caught:
            return
        caught.append(signum)
        raise KeyboardInterrupt

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    stop = _deadline(where)
    try:
        yield
    finally:
        stop()
        for s, h in old.items():
            signal.signal(s, h)


def _deadline(where: str):
    """Watch for Ctrl-C and SIGTERM from a thread, so the process ends even when the main
    thread is busy in compiled code and cannot run Python's signal handler.

    The operating system's signal handler writes the signal number to a pipe
    (``signal.set_wakeup_fd``) at once; this thread reads it, and if the process is still
    there :data:`GRACE_S` later, or on a second signal, prints one line and exits (worker
    processes of ``reproduce`` notice and remove their temporary files).  Returns the
    function that stops the watch.  POSIX only; elsewhere a no-op.
    """
    if os.name != "posix":
        return lambda: None
    import select
    import time

    r, w = os.pipe()
    os.set_blocking(w, False)
    try:
        old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    except ValueError:
        os.close(r)
        os.close(w)
        return lambda: None
    watched = (int(signal.SIGINT), int(signal.SIGTERM))

    def watch() -> None:
        first = None
        while True:
            timeout = None if first is None else max(0.0, first[1] + GRACE_S - time.monotonic())
            ready, _, _ = select.select([r], [], [], timeout)
            if not ready:
                why = f"clean-up took more than {GRACE_S:g} s"
                break
            data = os.read(r, 64)
            if not data:  # main() has finished
                return
            sigs = [b for b in data if b in watched]
            if sigs and first is None:
                first = (sigs.pop(0), time.monotonic())
            if sigs:
                why = "signalled again"
                break
        sig = signal.Signals(first[0])
        how = "" if sig == signal.SIGINT else f" ({sig.name})"
        # os.write: the main thread may hold sys.stderr's lock
        os.write(2, f"{where}: interrupted{how}; {why}, exiting now\n".encode())
        os._exit(EXIT_INTERRUPTED.get(sig, 130))

    t = threading.Thread(target=watch, name="tdeadrc-signal-deadline", daemon=True)
    t.start()

    def stop() -> None:
        signal.set_wakeup_fd(old_fd)
        os.close(w)
        t.join(1.0)
        os.close(r)

    return stop


#: errors whose message is written for the user (printed as they are, exit status 2):
#: every input error of the package derives from :class:`tdeadrc.errors.InputError`, a leaf
#: module, so catching it imports nothing numerical
#: exit status when the output's reader has gone (128 + SIGPIPE, as the shell reports it)
EXIT_BROKEN_PIPE = 141

INPUT_ERRORS: tuple[type[BaseException], ...] = (InputError, UsageError, KeyError,
                                                 UnsafeNameError, OutDirError)


def _interrupted(e: BaseException, caught: list) -> bool:
    """Whether ``e`` is what an interrupt became on its way up: once Ctrl-C or SIGTERM
    has raised KeyboardInterrupt, code it passes through may turn it into another error
    (Python itself does while a class is being created, as in an import: "Error calling
    __set_name__"), which is still the interrupt, not an internal error."""
    if caught:
        return True
    seen: set[int] = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tdeadrc`` console script.

    Exit status: 0 success; 2 bad input (one line on stderr naming the key, the value and
    the rule); 130 interrupted by Ctrl-C, 143 by SIGTERM; 141 the reader of the output
    closed it early (nothing printed); 1 an internal error (one line; ``TDEADRC_DEBUG=1``
    shows the traceback instead).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, or a usage error already printed on one line
        return e.code if isinstance(e.code, int) else 2
    debug = os.environ.get("TDEADRC_DEBUG", "") not in ("", "0")
    where = f"tdeadrc {args.command}"
    from ..sim.executor import single_blas_thread

    single_blas_thread()
    caught: list[int] = []
    with warnings.catch_warnings(), _signals(caught, where):
        from ..blocks.delay import RoundedDelayWarning

        warnings.showwarning = _show_warning(set())
        # every warning reaches the display, which reports each one once
        warnings.simplefilter("always", UserWarning)
        warnings.simplefilter("always", RoundedDelayWarning)
        try:
            try:
                _check_out(args)
                return int(args.func(args) or 0)
            except Exception as e:
                if _interrupted(e, caught):
                    raise KeyboardInterrupt from e
                raise
        except KeyboardInterrupt:
            sig = caught[-1] if caught else signal.SIGINT
            how = "" if sig == signal.SIGINT else f" ({signal.Signals(sig).name})"
            print(f"{where}: interrupted{how}", file=sys.stderr)
            return EXIT_INTERRUPTED.get(sig, 130)
        except INPUT_ERRORS as e:
            if debug:
                raise
            msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
            print(f"{where}: error: {_one_line(msg)}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            # the reader of the output went away (``tdeadrc list | head -1``): stop quietly,
            # as a command ended by SIGPIPE does; what is still buffered goes nowhere
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return EXIT_BROKEN_PIPE
        except (ValueError, TypeError, OSError) as e:
            # what bad input typically raises deeper down (a file that cannot be read, a
            # value numpy refuses): one line, as input errors
            if debug:
                raise
            print(f"{where}: error: {type(e).__name__}: {_one_line(str(e))}", file=sys.stderr)
            return 2
        except Exception as e:
            if debug:
                raise
            print(f"{where}: internal error: {type(e).__name__}: {_one_line(str(e))} "
                  "(set TDEADRC_DEBUG=1 for the traceback)", file=sys.stderr)
            return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
