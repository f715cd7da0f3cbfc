"""Anonymous ids kept in a browser's localStorage, so a reload is the same person.

viser gives every connection a new client id; the browser's localStorage is
what survives a reload (shared/viser-facts.md, section 1).
"""

from __future__ import annotations

import re
import secrets

LOCAL_STORAGE_TIMEOUT = 5.0


class ClientGone(Exception):
    """The browser left before its page was built; nothing of it is to be registered."""


def client_gone(client) -> bool:
    """Whether ``client`` has disconnected: viser drops it from its server's clients before
    it runs the disconnect callbacks (viser 1.1.1's own localStorage read asks the same)."""
    return client.client_id not in client._viser_server.get_clients()


def stored_id(client, key: str, pattern: re.Pattern, prefix: str, nbytes: int) -> str:
    """The id under ``key`` in this browser's localStorage if it matches ``pattern``,
    else a new ``prefix`` + random hex id, stored there. Raises :class:`ClientGone`
    when the browser left instead of answering (a new id would be a person stored
    for a visit that never was)."""
    value = stored_value(client, key)  # None where storage is blocked or slow: an id for this visit only
    if not value or not pattern.match(value):
        value = f"{prefix}{secrets.token_hex(nbytes)}"
        client.local_storage.set_item(key, value)
    return value


def stored_value(client, key: str) -> str | None:
    """What this browser keeps under ``key`` in its localStorage; None if nothing, or if
    storage is blocked or slow to answer. Raises :class:`ClientGone` when the browser left
    instead of answering."""
    try:
        return client.local_storage.get_item(key, timeout=LOCAL_STORAGE_TIMEOUT)
    except (TimeoutError, RuntimeError):
        if client_gone(client):
            raise ClientGone from None
        return None
