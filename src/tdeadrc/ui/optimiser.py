"""The tuner's optimiser controls: constraints, search settings, run and stop, outcome.

The constraints are the ``tdeadrc tune --require`` expressions, one per line, checked as
they are typed with the CLI's own parser and message
(:func:`tdeadrc.ui.tuning.parse_require`); the search is :func:`tdeadrc.tune`, run by
:func:`tdeadrc.ui.tuning.optimise` in a thread of its own, with a progress line per
generation and a stop button.  A design the search returns is applied to the page (and
becomes the previous-design ghost's successor, as any change does); a rejected search
(no candidate meets the constraints, or the simulation contradicts a margin the linear
model promised) is shown as rejected and the page keeps its design.
"""

from __future__ import annotations

import html
import threading
import time
from typing import TYPE_CHECKING

import panel as pn

from . import tuning

if TYPE_CHECKING:  # the page that holds these controls
    from .page import Tuner

#: accessible names of the controls
CONSTRAINTS = "optimiser constraints"
GENERATIONS = "optimiser generations"
POPULATION = "optimiser population"
SEED = "optimiser seed"


class OptimiserControls:
    """The optimiser's row of the page (see the module docstring).

    Parameters
    ----------
    tuner : Tuner
        The page: its design, its message line and its way of applying values.
    """

    def __init__(self, tuner: "Tuner") -> None:
        self.tuner = tuner
        self.outcome: tuning.TuneOutcome | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        d = tuning.TUNE_DEFAULTS
        self.require = pn.widgets.TextAreaInput(
            label=CONSTRAINTS, value="", height=70, width=330,
            placeholder="one per line, as tdeadrc tune --require, e.g.\n"
                        "gain_margin_db >= 6\ndelay_margin >= 0.01")
        self.require.param.watch(lambda ev: self.check(), "value")
        self.require_error = pn.pane.HTML("", width=330)
        self.generations = pn.widgets.IntInput(label=GENERATIONS, value=d["generations"],
                                               start=1, end=500, width=150)
        self.popsize = pn.widgets.IntInput(label=POPULATION, value=d["popsize"], start=1,
                                           end=100, width=140)
        self.seed = pn.widgets.IntInput(label=SEED, value=d["seed"], start=0, width=110)
        self.run_btn = pn.widgets.Button(label="run optimiser", color="primary")
        self.run_btn.on_click(lambda e: self.start())
        self.stop_btn = pn.widgets.Button(label="stop optimiser", disabled=True)
        self.stop_btn.on_click(lambda e: self._stop.set())
        self.result = pn.pane.HTML("", sizing_mode="stretch_width", name="optimiser result")
        self.layout = pn.Column(
            pn.Row(pn.Column(self.require, self.require_error),
                   pn.Column(pn.Row(self.generations, self.popsize, self.seed),
                             pn.Row(self.run_btn, self.stop_btn))),
            self.result, sizing_mode="stretch_width")

    def check(self) -> list[str] | None:
        """The typed constraints, or ``None`` (and the error shown) when one is refused."""
        from .page import USER_ERRORS, _message

        try:
            req = tuning.parse_require(self.tuner.design, self.require.value)
        except USER_ERRORS as e:
            self.require_error.object = (
                f'<div role="alert" id="require-error" style="color:#c62828;'
                f'font:12px sans-serif">{html.escape(_message(e))}</div>')
            return None
        self.require_error.object = ""
        return req

    def start(self) -> None:
        """Run the search (one at a time per page)."""
        from .page import USER_ERRORS, _message

        t = self.tuner
        if self._thread is not None and self._thread.is_alive():
            return
        req = self.check()
        if req is None:
            t._say("optimiser: fix the constraints first", ok=False)
            return
        self._stop.clear()
        self.run_btn.disabled = True
        self.stop_btn.disabled = False
        settings = (self.generations.value, self.popsize.value, self.seed.value)
        gen = t.pending.begin()  # pending until the search has ended (tdeadrc.ui.progress)

        def progress(p) -> None:
            t._say(f"optimiser: generation {p.generation}, {p.nfev} runs, best "
                   f"{p.best:.6g} ({p.elapsed_s:.1f} s)")
            if self._stop.is_set():
                raise StopIteration

        def run() -> None:
            try:
                o = tuning.optimise(t.design, settings[0], progress, req, settings[1],
                                     settings[2])
                self.outcome = o
                t._ui(lambda: setattr(self.result, "object", tuning.outcome_html(o)))
                t._say(o.summary, ok=o.rejected is None)
                if o.values is not None:
                    t._submit_values(o.values, t.speed, time.perf_counter())
            except USER_ERRORS as e:
                t._say(_message(e), ok=False)
            except Exception as e:  # noqa: BLE001  (the server survives; the page says so)
                t._say(f"optimiser failed: {type(e).__name__}: {_message(e)}",
                       ok=False)
            finally:
                t._ui(lambda: (setattr(self.run_btn, "disabled", False),
                               setattr(self.stop_btn, "disabled", True)))
                t.pending.end(gen)

        t._say("optimiser: starting…")
        self._thread = threading.Thread(target=run, name="tdeadrc-ui-tune", daemon=True)
        self._thread.start()


__all__ = ["CONSTRAINTS", "GENERATIONS", "OptimiserControls", "POPULATION", "SEED"]
