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

Display and bookkeeping only: no figure is computed here.
"""

from __future__ import annotations

import param
from panel.custom import JSComponent


class Progress(JSComponent):
    """Pending work and painted updates of one page (see the module docstring)."""

    requests = param.Integer(0, doc="requests received by the server")
    finished = param.Integer(0, doc="requests whose work is drawn (all before it too)")
    edits = param.Integer(0, doc="newest knob edit number the server has received")
    ack = param.Integer(0, doc="update the browser is to report once painted")
    painted = param.Integer(0, doc="newest update painted (browser to server)")

    # the browser's answer is what the server waits for: no debounce on it
    _debounce = 0

    _esm = """
    export function render({ model, el }) {
      const s = document.createElement('span');
      s.id = 'ui-progress';
      s.style.display = 'none';
      const idle = () => model.finished >= model.requests &&
                         model.edits >= (window.tdeadrcEditsSent || 0);
      window.tdeadrcIdle = idle;
      function show() {
        s.dataset.requests = String(model.requests);
        s.dataset.finished = String(model.finished);
        s.dataset.edits = String(model.edits);
        s.dataset.idle = idle() ? '1' : '0';
      }
      function painted() {
        const k = model.ack;
        requestAnimationFrame(() => setTimeout(() => {
          if (model.painted < k) model.painted = k;
        }, 0));
      }
      model.on('requests', show);
      model.on('finished', show);
      model.on('edits', show);
      model.on('ack', painted);
      el.append(s);
      show();
    }
    """


__all__ = ["Progress"]
