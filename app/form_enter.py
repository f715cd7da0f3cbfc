"""Enter in a form's text field submits what was typed, not what reached the server before.

viser 1.1.1's page sends every control message (a field's new value, a click, a form's submit)
through one sender that holds back what comes within 50 ms of the message before it and, when
more than one comes meanwhile, sends only the last. Typing into two fields and pressing Enter
within 50 ms (a password manager filling the sign-in form, a fast typist's last key and Enter)
sent the submit in place of the last field's value: the server checked the passphrase as it was
before, "Wrong passphrase", and counted the attempt (seen in CI, where the browser test fills both
fields and presses Enter at once).

This script, run once in each page (:func:`install`, on connect), takes Enter in a text field
inside a form and submits that form ``SETTLE_MS`` after the last change to any field of it, when
every value held back has gone out; the submit itself is the form's own (``requestSubmit``), which
viser turns into its submit message.
"""

from __future__ import annotations

from app.page_style import run_page_script

SETTLE_MS = 150
"""Wait after a form's last change before its submit: three times the sender's 50 ms."""

ENTER_JS = """
(function () {
  if (window.__ganrrtEnter) return;
  window.__ganrrtEnter = true;
  const settle = SETTLE_MS;
  const lastChange = new WeakMap();
  const pending = new WeakMap();
  function submitLater(form) {
    clearTimeout(pending.get(form));
    const wait = Math.max(settle - (performance.now() - (lastChange.get(form) || 0)), 0);
    pending.set(form, setTimeout(function () {
      if (performance.now() - (lastChange.get(form) || 0) < settle) { submitLater(form); return; }
      pending.delete(form);
      if (form.isConnected) form.requestSubmit();
    }, wait));
  }
  document.addEventListener('input', function (e) {
    const form = e.target && e.target.form;
    if (form) lastChange.set(form, performance.now());
  }, true);
  document.addEventListener('keydown', function (e) {
    const el = e.target;
    if (e.key !== 'Enter' || e.isComposing || !el || el.tagName !== 'INPUT' || !el.form) return;
    e.preventDefault();  // not the browser's own submit, which goes out at once
    submitLater(el.form);
  }, true);
})();
""".replace("SETTLE_MS", str(SETTLE_MS))


def install(client) -> None:
    """Run the script in ``client``'s page; where it cannot be sent, Enter submits at once, as
    viser's page does."""
    run_page_script(client, ENTER_JS)
