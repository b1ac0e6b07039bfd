"""One tunable field on the page: a slider and a typed value, with an inline error.

A Panel :class:`~panel.custom.JSComponent` made of a native ``<input type="range">`` (role
``slider``, accessible name ``"<path> slider"``) and a text box (accessible name
``"<path>"``, the field path), so that every control is reachable by the scenario field it
sets.  The browser only maps the slider's position to a value (log or linear between
``start`` and ``end``) and reports what the user typed or dragged as text; the server
parses and validates it (:meth:`tdeadrc.ui.knobs.Knob.check`, then the whole scenario) and
answers with the value in force and, if the text was refused, the error to show.
"""

from __future__ import annotations

import param
from panel.custom import JSComponent


class KnobWidget(JSComponent):
    """Slider plus typed value of one field (see the module docstring)."""

    path = param.String(doc="field path, the accessible name of the text box")
    shown = param.String(doc="value in force, as shown (server to browser)")
    exact = param.String(doc="value in force, every digit (the text box's tooltip)")
    edit = param.String(doc="'<number>|<text>': what the user typed or dragged, numbered "
                        "across the page's edits (tdeadrc.ui.progress)")
    error = param.String(doc="why the last typed value was refused ('' when it was not)")
    note = param.String(doc="how a derived value follows from others")
    start = param.Number(1.0)
    end = param.Number(10.0)
    log = param.Boolean(False)
    readonly = param.Boolean(False)

    # Panel waits 50 ms after a browser edit before handing it to the server's watchers, to
    # merge rapid changes; the page's newest-job worker already drops overtaken work, so
    # that wait would only add to every change's latency
    _debounce = 0

    _esm = """
    export function render({ model, el }) {
      const box = document.createElement('div');
      box.className = 'knob';
      const head = document.createElement('div');
      head.className = 'knob-head';
      const name = document.createElement('span');
      name.className = 'knob-name';
      name.textContent = model.path;
      const text = document.createElement('input');
      text.type = 'text';
      text.className = 'knob-text';
      text.setAttribute('aria-label', model.path);
      head.append(name, text);
      const range = document.createElement('input');
      range.type = 'range';
      range.min = '0'; range.max = '1000'; range.step = '1';
      range.className = 'knob-range';
      range.setAttribute('aria-label', model.path + ' slider');
      const err = document.createElement('div');
      err.className = 'knob-error';
      err.setAttribute('role', 'alert');
      const note = document.createElement('div');
      note.className = 'knob-note';
      box.append(head, range, err, note);
      el.append(box);
      const lg = (v) => Math.log10(v);
      function toValue(p) {
        const f = p / 1000;
        if (model.log) return Math.pow(10, lg(model.start) + f * (lg(model.end) - lg(model.start)));
        return model.start + f * (model.end - model.start);
      }
      function toPos(v) {
        let f;
        if (model.log) f = (lg(v) - lg(model.start)) / (lg(model.end) - lg(model.start));
        else f = (v - model.start) / (model.end - model.start);
        if (!isFinite(f)) f = 0.5;
        return Math.round(1000 * Math.min(1, Math.max(0, f)));
      }
      // each edit is numbered across the page's knobs, so that the page can tell whether
      // the newest one sent has reached the server (tdeadrc.ui.progress)
      function send(t) {
        window.tdeadrcEditsSent = (window.tdeadrcEditsSent || 0) + 1;
        model.edit = window.tdeadrcEditsSent + '|' + t;
      }
      function show() {
        text.value = model.shown;
        text.title = model.exact;
        const v = parseFloat(model.shown);
        if (isFinite(v)) range.value = String(toPos(v));
        err.textContent = model.error;
        text.setAttribute('aria-invalid', model.error ? 'true' : 'false');
        note.textContent = model.note;
        text.readOnly = model.readonly;
        range.disabled = model.readonly;
      }
      range.addEventListener('input', () => {
        const v = Number(toValue(+range.value).toPrecision(6));
        text.value = String(v);
        send(String(v));
      });
      text.addEventListener('change', () => send(text.value));
      model.on('shown', show);
      model.on('exact', show);
      model.on('error', show);
      model.on('note', show);
      model.on('start', show);
      model.on('end', show);
      model.on('readonly', show);
      show();
    }
    """

    _stylesheets = ["""
    .knob { font: 13px sans-serif; margin: 2px 0 6px 0; }
    .knob-head { display: flex; justify-content: space-between; align-items: center; gap: 6px; }
    .knob-name { font-family: monospace; }
    .knob-text { width: 9em; font-family: monospace; }
    .knob-text[aria-invalid=true] { border: 2px solid #c62828; }
    .knob-range { width: 100%; margin: 2px 0; }
    .knob-error { color: #c62828; font-size: 12px; }
    .knob-note { color: #666; font-size: 11px; }
    """]


__all__ = ["KnobWidget"]
