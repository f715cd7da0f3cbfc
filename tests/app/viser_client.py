"""A small Python client that speaks viser 1.1.1's websocket protocol.

It stands in for a browser in tests and in the load benchmark: it keeps the
GUI and scene state the server sends, answers localStorage reads from its
own dict, and can click buttons, hold them, press hotkeys, edit text and
drag scene nodes, all by label or node name.

Wire protocol (shared/viser-facts.md, section 7, and viser's infra source):

* subprotocol ``viser-v1.1.1``; the server registers the client only after
  its first ``ViewerCameraMessage``;
* client -> server: plain msgpack of ``{"type": <message class>, **fields}``;
* server -> client: ``[u64 raw length][u64 compressed length][zstd(msgpack
  {"messages": [...], ...})][8-byte aligned raw buffers]``, where numpy
  arrays appear as ``{"__binary_index": i, "dtype": ...}`` placeholders.

This depends on viser's message schema, hence the pin ``viser==1.1.1``.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np
import viser
import zstandard
from websockets.sync.client import connect

SUBPROTOCOL = f"viser-v{viser.__version__}"


@dataclass
class GuiElement:
    uuid: str
    type: str
    props: dict
    container: str
    value: Any = None

    @property
    def label(self) -> str | None:
        return self.props.get("label")


@dataclass
class SceneNode:
    name: str
    type: str
    props: dict
    owner: str
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    updated_at: float = 0.0
    """time.perf_counter() when a message last changed position or orientation."""


@dataclass
class Received:
    at: float
    """time.perf_counter() on arrival."""
    message: dict


class ViserTestClient:
    """One fake browser tab. Thread-safe; state is read under ``self.cond``."""

    def __init__(self, url: str, *, local_storage: dict[str, str] | None = None,
                 size: tuple[int, int] = (1280, 800), headers: dict[str, str] | None = None,
                 drop_on_read: str | None = None, report_on_fov: bool = False):
        """``headers``: extra HTTP headers of the websocket handshake (what a reverse proxy adds).
        ``drop_on_read``: a localStorage key; when the server asks for it, the connection is cut
        instead of answered (a tab gone while the server builds its page). ``report_on_fov``:
        answer a field-of-view message with a camera report of ``size``, as viser's browser
        client does."""
        self.drop_on_read = drop_on_read
        self.report_on_fov = report_on_fov
        self.url = url.replace("http://", "ws://")
        self.headers = dict(headers or {})
        self.local_storage: dict[str, str] = dict(local_storage or {})
        self.size = size
        self.gui: dict[str, GuiElement] = {}
        self.commands: dict[str, dict] = {}
        self.scene: dict[tuple[str, str], SceneNode] = {}
        self.camera: dict[str, Any] = {}
        self.log: list[Received] = []
        self.keep_log = True
        self.listeners: list[Callable[[Received], None]] = []
        self.cond = threading.Condition()
        self.closed = False
        self._ws = None
        self._thread: threading.Thread | None = None
        self._send_lock = threading.Lock()
        self._zstd = zstandard.ZstdDecompressor()

    # ------------------------------------------------------------ connection

    def connect(self, timeout: float = 10.0) -> ViserTestClient:
        self._ws = connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=timeout,
                           max_size=None, compression=None, additional_headers=self.headers or None)
        self._thread = threading.Thread(target=self._recv_loop, daemon=True, name="viser-test-client")
        self._thread.start()
        self.send_camera()
        return self

    def send_camera(self, position=(0.0, 0.0, 10.0), look_at=(0.0, 0.0, 0.0), fov=0.9) -> None:
        self.send(self._camera_message(position, look_at, fov))

    def _camera_message(self, position, look_at, fov) -> dict:
        """A camera report at the canvas size this client has now."""
        w, h = self.size
        return {"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": tuple(position),
                "fov": fov, "near": 0.01, "far": 1000.0, "image_height": h, "image_width": w,
                "look_at": tuple(look_at), "up_direction": (0.0, 0.0, 1.0)}

    def _camera_report(self) -> dict:
        """The camera the server last set, at the canvas size this client has now."""
        return self._camera_message(self.camera.get("Position", {}).get("position", (0.0, 0.0, 10.0)),
                                    self.camera.get("LookAt", {}).get("look_at", (0.0, 0.0, 0.0)),
                                    self.camera["Fov"]["fov"])

    def orbit_camera(self, timeout: float = 10.0) -> None:
        """Report the camera orbited 50 degrees off straight down over the map's centre (a drag
        on the map that missed what it meant to grab), and wait for the server to set the camera
        again (a timeout if it leaves the view tilted)."""
        x, y, z = self.camera["Position"]["position"]
        sets = lambda: sum(r.message["type"] == "SetCameraPositionMessage" for r in list(self.log))  # noqa: E731
        n = sets()
        self.send_camera(position=(x, y - 0.77 * z, 0.64 * z), look_at=(x, y, 0.0))
        self.wait_for(lambda: sets() > n, timeout, "the server to set the camera again")

    def narrow_after_first_fit(self, size: tuple[int, int]) -> None:
        """The canvas takes ``size`` right after this client answered the server's first
        field-of-view message, and says nothing of it (the browser's report of the resize
        carried the size from before)."""
        def narrow(rec: Received) -> None:
            if rec.message["type"] == "SetCameraFovMessage":
                self.size = size
                self.listeners.remove(narrow)
        self.listeners.append(narrow)

    def drop(self) -> None:
        """Cut the connection without a websocket close handshake (a network drop)."""
        self._cut()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _cut(self) -> None:
        if self._ws is not None and not self.closed:
            self.closed = True
            try:
                self._ws.socket.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self._ws.socket.close()

    def close(self) -> None:
        """Close the socket cleanly (like closing the tab)."""
        if self._ws is not None and not self.closed:
            self.closed = True
            self._ws.close()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def __enter__(self):
        return self if self._ws is not None else self.connect()

    def __exit__(self, *exc):
        self.close()

    def send(self, msg: dict) -> None:
        data = msgspec.msgpack.encode(msg)
        with self._send_lock:
            self._ws.send(data)

    # ------------------------------------------------------------ receiving

    def _recv_loop(self) -> None:
        try:
            for raw in self._ws:
                now = time.perf_counter()
                for msg in self._decode(raw):
                    self._apply(Received(now, msg))
        except Exception:
            pass  # connection closed
        finally:
            with self.cond:
                self.closed = True
                self.cond.notify_all()

    def _decode(self, raw: bytes) -> list[dict]:
        inner_len = int.from_bytes(raw[0:8], "little")
        comp_len = int.from_bytes(raw[8:16], "little")
        payload = msgspec.msgpack.decode(self._zstd.decompress(raw[16:16 + comp_len], max_output_size=inner_len))
        buffers = []
        off = 16 + comp_len
        for n in payload.get("binaryBufferLengths", ()):
            off += (8 - off % 8) % 8
            buffers.append(raw[off:off + n])
            off += n
        return [_resolve(m, buffers) for m in payload["messages"]]

    def _apply(self, rec: Received) -> None:
        m = rec.message
        t = m["type"]
        reply = None
        with self.cond:
            if self.keep_log:
                self.log.append(rec)
            if "props" in m and "uuid" in m and t.startswith("Gui") and t.endswith("Message"):
                self.gui[m["uuid"]] = GuiElement(m["uuid"], t, dict(m["props"]), m.get("container_uuid", "root"),
                                                 m.get("value"))
            elif t == "GuiUpdateMessage" and m["uuid"] in self.gui:
                el = self.gui[m["uuid"]]
                for k, v in m["updates"].items():
                    if k == "value":
                        el.value = v
                    else:
                        el.props[k] = v
            elif t == "GuiRemoveMessage":
                self.gui.pop(m["uuid"], None)
            elif t == "ResetGuiMessage":
                self.gui.clear()
            elif t == "RegisterCommandMessage":
                self.commands[m["uuid"]] = dict(m["props"])
            elif t == "CommandUpdateMessage" and m["uuid"] in self.commands:
                self.commands[m["uuid"]].update(m["updates"])
            elif t == "RemoveCommandMessage":
                self.commands.pop(m["uuid"], None)
            elif "name" in m and "props" in m and t.endswith("Message"):
                key = (m["name"], m.get("owner", ""))
                self.scene[key] = SceneNode(m["name"], t, dict(m["props"]), m.get("owner", ""),
                                            updated_at=rec.at)
            elif t == "SetPositionMessage":
                node = self.scene.get((m["name"], m.get("owner", "")))
                if node:
                    node.position, node.updated_at = tuple(m["position"]), rec.at
            elif t == "SetOrientationMessage":
                node = self.scene.get((m["name"], m.get("owner", "")))
                if node:
                    node.wxyz, node.updated_at = tuple(m["wxyz"]), rec.at
            elif t == "SceneNodeUpdateMessage":
                node = self.scene.get((m["name"], m.get("owner", "")))
                if node:
                    node.props.update(m["updates"])
            elif t == "RemoveSceneNodeMessage":
                self.scene.pop((m["name"], m.get("owner", "")), None)
            elif t.startswith("SetCamera"):
                # Keyed by message: SetCameraUpDirectionMessage also calls its field "position".
                self.camera[t[len("SetCamera"):-len("Message")]] = m
                if t == "SetCameraFovMessage" and self.report_on_fov:
                    reply = self._camera_report()
            elif t == "LocalStorageSetItemMessage":
                self.local_storage[m["key"]] = m["value"]
            elif t == "LocalStorageRemoveItemMessage":
                self.local_storage.pop(m["key"], None)
            elif t == "LocalStorageClearMessage":
                self.local_storage.clear()
            elif t == "LocalStorageGetItemRequestMessage" and m["key"] == self.drop_on_read:
                reply = "cut"
            elif t == "LocalStorageGetItemRequestMessage":
                reply = {"type": "LocalStorageGetItemResponseMessage", "value": self.local_storage.get(m["key"]),
                         "error": None, "request_uuid": m["request_uuid"]}
            listeners = list(self.listeners)
            self.cond.notify_all()
        if reply == "cut":
            self._cut()
            return
        if reply is not None:
            self.send(reply)
        for fn in listeners:
            fn(rec)

    # ------------------------------------------------------------ queries

    def wait_for(self, predicate: Callable[[], Any], timeout: float = 10.0, what: str = "condition"):
        """Wait until ``predicate()`` (evaluated under the lock) is truthy; return it."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                got = predicate()
                if got:
                    return got
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
                if self.closed:
                    raise ConnectionError(f"connection closed while waiting for {what}")
                self.cond.wait(min(left, 0.1))

    def shown(self, el: GuiElement) -> bool:
        """Visible, with every folder around it visible too."""
        seen = 0
        while el is not None and seen < 50:
            if not el.props.get("visible", True):
                return False
            el = self.gui.get(el.container)
            seen += 1
        return True

    def element(self, label: str, *, type: str | None = None, shown: bool | None = True) -> GuiElement | None:
        with self.cond:
            for el in self.gui.values():
                if el.label == label and (type is None or el.type == type) \
                        and (shown is None or self.shown(el) == shown):
                    return el
        return None

    def wait_element(self, label: str, timeout: float = 10.0, **kw) -> GuiElement:
        return self.wait_for(lambda: self.element(label, **kw), timeout, f"GUI element {label!r}")

    def markdown(self) -> str:
        """All markdown now shown, in creation order, one block per line."""
        with self.cond:
            return "\n".join(el.props.get("_markdown", "") for el in self.gui.values()
                             if el.type == "GuiMarkdownMessage" and self.shown(el))

    def wait_shown(self, text: str, since: int, timeout: float = 10.0) -> None:
        """Wait until a markdown containing ``text`` has arrived in ``self.log[since:]``, even if
        it was replaced since: for short-lived lines (a path shown at test speed) that a wait on
        what is shown now could miss, the receiving thread having applied the next message first."""
        def arrived() -> bool:
            for rec in self.log[since:]:
                m = rec.message
                md = m.get("props", {}).get("_markdown") if "props" in m else m.get("updates", {}).get("_markdown")
                if isinstance(md, str) and text in md:
                    return True
            return False
        self.wait_for(arrived, timeout, f"markdown {text!r} (since message {since})")

    def wait_markdown(self, text: str, timeout: float = 10.0) -> str:
        return self.wait_for(lambda: text in self.markdown() and self.markdown(), timeout, f"markdown {text!r}")

    def scene_names(self) -> list[str]:
        with self.cond:
            return [name for name, _owner in self.scene]

    def node(self, name: str) -> SceneNode | None:
        with self.cond:
            for (n, _owner), node in self.scene.items():
                if n == name:
                    return node
        return None

    def command(self, hotkey: str) -> tuple[str, dict]:
        with self.cond:
            for uuid, props in self.commands.items():
                if props.get("hotkey") == hotkey:
                    return uuid, props
        raise KeyError(f"no command on hotkey {hotkey!r}")

    # ------------------------------------------------------------ actions

    def click(self, label: str, timeout: float = 10.0) -> None:
        el = self.wait_element(label, timeout)
        self.send({"type": "GuiUpdateMessage", "uuid": el.uuid, "updates": {"value": True}})

    def click_uuid(self, uuid: str) -> None:
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})

    def set_value(self, label: str, value) -> None:
        self.set_value_uuid(self.wait_element(label).uuid, value)

    def set_value_uuid(self, uuid: str, value) -> None:
        """What a browser sends for a changed input, or a tapped button of a button row."""
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

    def hold(self, label: str, seconds: float, hz: float = 20.0) -> None:
        """Press and hold a button: hold messages at ``hz`` for ``seconds`` (as the browser sends them)."""
        el = self.wait_element(label)
        end = time.perf_counter() + seconds
        nxt = time.perf_counter()
        while nxt < end:
            self.hold_once(el.uuid, hz)
            nxt += 1.0 / hz
            time.sleep(max(0.0, nxt - time.perf_counter()))

    def hold_once(self, uuid: str, hz: float = 20.0) -> None:
        self.send({"type": "GuiButtonHoldMessage", "uuid": uuid, "frequency": float(hz)})

    def press(self, hotkey: str) -> None:
        """One key-down of a hotkey (the browser sends one trigger per key-down and per auto-repeat)."""
        uuid, _ = self.command(hotkey)
        self.send({"type": "CommandTriggerMessage", "uuid": uuid})

    def drag(self, name: str, points, hz: float = 20.0, grab=None, release: bool = True) -> None:
        """Drag node ``name`` with the pointer through world ``points`` (x, y[, z]).

        ``grab``: where on the node the pointer went down (default: its position);
        ``release=False`` keeps the button down at the last point (:meth:`release_drag`).
        """
        g, pts = self._grab(name, grab), [self._point(p, grab, name) for p in points]
        self.send(self._drag_message(name, "start", g, g))
        for p in pts:
            time.sleep(1.0 / hz)
            self.send(self._drag_message(name, "update", g, p))
        if release:
            self.send(self._drag_message(name, "end", g, pts[-1] if pts else g))

    def release_drag(self, name: str, at, grab=None) -> None:
        """Let go of a drag of node ``name`` held with ``release=False``, at world ``at``."""
        self.send(self._drag_message(name, "end", self._grab(name, grab), self._point(at, grab, name)))

    def _grab(self, name: str, grab) -> tuple:
        node = self.node(name)
        if node is None:
            raise KeyError(f"no scene node {name!r}")
        return tuple(float(v) for v in (grab if grab is not None else node.position))

    def _point(self, p, grab, name: str) -> tuple:
        g = self._grab(name, grab)
        return tuple(float(v) for v in p) + (g[2],) * (3 - len(p))

    def _drag_message(self, name: str, phase: str, grab: tuple, end: tuple) -> dict:
        return {"type": "SceneNodeDragMessage", "phase": phase, "name": name, "instance_index": None,
                "start_position": grab, "start_screen_pos": (0.5, 0.5), "end_position": end,
                "end_screen_pos": (0.5, 0.5), "button": "left", "modifier": None, "owner": self.node(name).owner}


def _resolve(value, buffers):
    """Replace binary placeholders with numpy arrays."""
    if isinstance(value, dict):
        if "__binary_index" in value and "dtype" in value:
            return np.frombuffer(buffers[value["__binary_index"]], dtype=np.dtype(value["dtype"]))
        return {k: _resolve(v, buffers) for k, v in value.items()}
    if isinstance(value, list):
        return [_resolve(v, buffers) for v in value]
    return value
