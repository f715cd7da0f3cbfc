"""A number field emptied and left shows again the value the server holds.

viser 1.1.1's number input ignores a text that is no number (``""``, ``"-"``): it sends nothing,
so the server keeps the field's last value while the field shows nothing, and a training started
then ran with a number the page did not show (a QA pass: the status line said what ran, the field
did not). This script, run once in each page (:func:`install`, on connect), remembers each number
input's last text that is a number and, when the focus leaves an input whose text is none, puts
that text back through the input's own ``input`` event, so that viser's state and the server's
agree with what is shown (the value sent is the one the server holds already).
"""

from __future__ import annotations

from app.page_style import run_page_script

NUMBER_JS = """
(function () {
  if (window.__numberFields) return;
  window.__numberFields = true;
  const setValue = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
  const last = new WeakMap();
  function numberInput(el) {
    return el && el.tagName === 'INPUT' && el.closest('.mantine-NumberInput-root') ? el : null;
  }
  function isNumber(text) { return text.trim() !== '' && isFinite(Number(text)); }
  function remember(e) {
    const el = numberInput(e.target);
    if (el && isNumber(el.value)) last.set(el, el.value);
  }
  document.addEventListener('focusin', remember, true);
  document.addEventListener('input', remember, true);
  document.addEventListener('focusout', function (e) {
    const el = numberInput(e.target);
    if (!el || isNumber(el.value) || !last.has(el)) return;
    setValue.call(el, last.get(el));
    el.dispatchEvent(new Event('input', {bubbles: true}));
  }, true);
})();
"""


def install(client) -> None:
    """Run the script in ``client``'s page; where it cannot be sent the fields behave as viser's."""
    run_page_script(client, NUMBER_JS)
