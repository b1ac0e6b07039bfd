"""What the page has still to draw, told to the browser, and what the browser has painted.

:class:`Progress` is an invisible Panel :class:`~panel.custom.JSComponent` that carries two
things between the server and the browser:

* **nothing pending**: the server counts the requests it has received (design changes,
  controller picks, buttons) and those whose work is all drawn; the browser counts the knob
  edits it has sent (each edit carries that number, :mod:`tdeadrc.ui.knobwidget`) and the
  server says the newest one it has received.  The page is idle when every request is drawn
  and every edit sent has arrived; the element ``#ui-progress`` says so in ``data-idle``
  and ``window.tdeadrcIdle()`` answers it at any moment (the browser tests wait for it
  instead of for a quiet spell);
* **painted**: the server asks the browser to say when an update has been painted
  (:attr:`Progress.ack`); the browser answers after the next animation frame
  (:attr:`Progress.painted`).  The tuner holds its slow analysis step until the margins are
  on the screen, so that step does not compete with the browser for the processor while it
  draws them.

The counts travel together, numbered (:attr:`Progress.counts`), and the browser keeps the
newest number it has seen: an update of them that reaches the page after a newer one (or
twice) changes nothing.  Each is sent once more a second later while it is the newest, so
that one the page did not get is made good (on clean-clone test runs under heavy load the
page was seen to miss an update the server had made).

Display and bookkeeping only: no figure is computed here.
"""

from __future__ import annotations

import threading
from typing import Callable

import param
from panel.custom import JSComponent


#: the counts are sent once more this long after they were sent [ms] (see the module
#: docstring)
RESEND_MS = 1000


class Progress(JSComponent):
    """Pending work and painted updates of one page (see the module docstring)."""

    requests = param.Integer(0, doc="requests received by the server")
    finished = param.Integer(0, doc="requests whose work is drawn (all before it too)")
    edits = param.Integer(0, doc="newest knob edit number the server has received")
    counts = param.List([0, 0, 0, 0], doc="[number, requests, finished, edits]: the counts "
                        "as the browser shows them, numbered in the order sent")
    ack = param.Integer(0, doc="update the browser is to report once painted")
    painted = param.Integer(0, doc="newest update painted (browser to server)")

    # the browser's answer is what the server waits for: no debounce on it
    _debounce = 0

    _esm = """
    export function render({ model, el }) {
      const s = document.createElement('span');
      s.id = 'ui-progress';
      s.style.display = 'none';
      // the newest counts received: [number, requests, finished, edits]
      let c = model.counts.slice();
      const idle = () => c[2] >= c[1] && c[3] >= (window.tdeadrcEditsSent || 0);
      window.tdeadrcIdle = idle;
      function show() {
        s.dataset.requests = String(c[1]);
        s.dataset.finished = String(c[2]);
        s.dataset.edits = String(c[3]);
        s.dataset.idle = idle() ? '1' : '0';
      }
      function take() {
        const n = model.counts;
        if (n[0] > c[0]) { c = n.slice(); show(); }
      }
      function painted() {
        const k = model.ack;
        requestAnimationFrame(() => setTimeout(() => {
          if (model.painted < k) model.painted = k;
        }, 0));
      }
      model.on('counts', take);
      model.on('ack', painted);
      el.append(s);
      show();
    }
    """


class Pending:
    """The counts a :class:`Progress` shows, kept for one page from any thread.

    A request (:meth:`begin`) is pending until :meth:`end` of its number, called once
    however its work ends (drawn, dropped for a newer one, failed).  ``finished`` is the
    newest number below which nothing is pending.

    Parameters
    ----------
    marker : Progress
        The page's element.
    on_page : callable
        Runs a function on the page's event loop (after the updates already asked for).
    later : callable, optional
        ``later(fn, ms)`` runs ``fn`` on the event loop ``ms`` milliseconds from now: the
        counts are sent once more :data:`RESEND_MS` after they were sent (not without it).
    """

    def __init__(self, marker: Progress, on_page: Callable[[Callable[[], None]], None],
                 later: Callable[[Callable[[], None], int], None] | None = None) -> None:
        self.marker, self._on_page, self._later = marker, on_page, later
        self._sent = 0   # the number of the counts last sent (Progress.counts), and them
        self._sent_counts = [0, 0, 0]
        self.requests = 0
        self.open: set[int] = set()
        self.edits = 0
        self._lock = threading.Lock()
        self._publishing = False   # an update of the counts waits for the event loop
        #: the update waiting for the browser to paint it: (number, event)
        self._paint: tuple[int, threading.Event] | None = None
        marker.param.watch(self._on_painted, "painted")

    def begin(self) -> int:
        """Count a request; its work ends with :meth:`end` of the number returned."""
        with self._lock:
            self.requests += 1
            gen = self.requests
            self.open.add(gen)
        self._publish()
        return gen

    def end(self, gen: int) -> None:
        """The work of request ``gen`` is drawn, dropped or failed (once)."""
        with self._lock:
            self.open.discard(gen)
        self._publish()

    def edit_seen(self, edit: str) -> None:
        """Note the number of a knob edit received (``'<number>|<text>'``)."""
        head = edit.split("|", 1)[0] if "|" in edit else ""
        if head.isdigit():
            with self._lock:
                self.edits = max(self.edits, int(head))
            self._publish()

    def ask_paint(self) -> tuple[int, threading.Event]:
        """A number for the next update to carry in :attr:`Progress.ack` (set it in that
        update) and the event set once the browser has painted it."""
        with self._lock:
            self._paint = (self.marker.ack + 1, threading.Event())
            return self._paint

    def _on_painted(self, event) -> None:
        wait = self._paint
        if wait is not None and event.new >= wait[0]:
            wait[1].set()

    def _publish(self) -> None:
        """Tell the browser the counts as they are when the update is made (so an update
        never says more is drawn than the updates sent before it drew); one update while
        several changes of the counts wait for the event loop."""
        def show() -> None:
            with self._lock:
                self._publishing = False
                done = self.requests if not self.open else min(self.open) - 1
                values = dict(requests=self.requests, edits=self.edits,
                              finished=max(self.marker.finished, done))
                self._sent += 1
                n = self._sent
                self._sent_counts = [values["requests"], values["finished"], values["edits"]]
                counts = [n] + self._sent_counts
            self.marker.param.update(**values, counts=counts)
            if self._later is not None:
                self._later(lambda: self._on_page(lambda: again(n)), RESEND_MS)

        def again(n: int) -> None:
            # the same counts under a new number, unless newer ones were sent meanwhile
            with self._lock:
                if n != self._sent:
                    return
                self._sent += 1
                counts = [self._sent] + self._sent_counts
            self.marker.counts = counts

        with self._lock:
            if self._publishing:
                return
            self._publishing = True
        self._on_page(show)


__all__ = ["Pending", "Progress"]
