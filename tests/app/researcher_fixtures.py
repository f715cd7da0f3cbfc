"""Shared pieces of the researcher-page tests: a tiny dataset to train on, a
server with the researcher role, and a websocket client that can click the
map, upload files and receive downloads.

The dataset is the corridor of teleop_fixtures (5 x 2 m) in three
scenarios, two in the training split and one in the test split, each with
two synthetic-volunteer demonstrations, plus one demonstration relabelled
as a teleop drive by volunteer "v-alice". Training on it with 2 epochs,
R = 1 and 1000 nodes takes a few seconds.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import signal
import uuid as _uuid
from pathlib import Path

import numpy as np
import pytest
from support import poll, register_models  # noqa: F401  (the researcher tests import them from here)
from teleop_fixtures import corridor_scenarios
from viser_client import ViserTestClient

PASSPHRASE = "correct horse battery"
RESEARCHER = "Researcher"
ALICE = "v-alice"


def write_training_dataset(root: Path) -> Path:
    from storage.formats import write_dataset
    from training.volunteer import demonstrations_for

    scns = corridor_scenarios(3)
    scns[2] = dataclasses.replace(scns[2], split="test")
    demos = []
    for s in scns:
        demos += demonstrations_for(s, seed=0, count=2)
    # one "teleop" drive of a named volunteer, for the per-source and per-volunteer choices
    demos[0] = dataclasses.replace(demos[0], source="teleop", volunteer=ALICE, id="corridor_a__v-alice")
    write_dataset(root, scns, demos)
    return root


@pytest.fixture(scope="session")
def training_dataset(tmp_path_factory) -> Path:
    return write_training_dataset(tmp_path_factory.mktemp("researcher") / "dataset")


def make_server(db: Path, dataset: Path, **researcher_kw):
    from app.researcher import ResearcherApp
    from app.server import GanrrtServer
    from app.teleop import TeleopApp

    researcher_kw.setdefault("train_workers", 1)
    researcher_kw.setdefault("housekeeping_every", 0.5)
    srv = GanrrtServer(db, host="127.0.0.1", port=0, bundled=dataset, verbose=False,
                       roles=[TeleopApp, functools.partial(ResearcherApp, **researcher_kw)])
    srv.store.set_researcher_passphrase(PASSPHRASE)
    return srv


def stop_server(srv) -> None:
    app = srv.apps["researcher"]
    procs = list(app.training.processes.values())
    job = app.evaluation.poll()
    if job is not None and job.proc.poll() is None:  # an evaluation left running: its result is not wanted
        os.killpg(job.proc.pid, signal.SIGTERM)
        procs.append(job.proc)
    srv.close()
    for p in procs:  # a test that ends mid-training must not leave it running
        try:
            p.wait(timeout=60)
        except Exception:
            p.kill()
            p.wait(timeout=10)


@pytest.fixture
def rserver(tmp_path, training_dataset):
    srv = make_server(tmp_path / "app.db", training_dataset)
    yield srv
    stop_server(srv)



class ResearcherClient(ViserTestClient):
    """The test client plus map clicks, uploads and downloads."""

    def __init__(self, url, **kw):
        super().__init__(url, **kw)
        self.listeners.append(self._collect)
        self._downloads: dict[str, dict] = {}
        self.downloads: list[tuple[str, bytes]] = []

    def _collect(self, rec) -> None:
        m = rec.message
        if m["type"] == "FileTransferStartDownload":
            self._downloads[m["transfer_uuid"]] = {"name": m["filename"], "n": m["part_count"], "parts": {}}
        elif m["type"] == "FileTransferPart" and m["transfer_uuid"] in self._downloads:
            d = self._downloads[m["transfer_uuid"]]
            content = m["content"]
            d["parts"][m["part_index"]] = content.tobytes() if isinstance(content, np.ndarray) else bytes(content)
            if len(d["parts"]) == d["n"]:
                with self.cond:
                    self.downloads.append((d["name"], b"".join(d["parts"][i] for i in range(d["n"]))))
                    self.cond.notify_all()

    # ------------------------------------------------------------ controls of one tab

    def _tab_container(self, tab: str) -> str | None:
        for el in self.gui.values():
            if el.type == "GuiTabGroupMessage":
                labels = list(el.props.get("_tab_labels", ()))
                if tab in labels:
                    return el.props["_tab_container_ids"][labels.index(tab)]
        return None

    def _inside(self, el, container: str) -> bool:
        for _ in range(50):
            if el.container == container:
                return True
            el = self.gui.get(el.container)
            if el is None:
                return False
        return False

    def in_tab(self, tab: str, label: str, timeout: float = 10.0, shown: bool | None = True):
        """The control labelled ``label`` in tab ``tab`` of the page."""
        def find():
            box = self._tab_container(tab)
            if box is None:
                return None
            return next((el for el in self.gui.values() if el.label == label and self._inside(el, box)
                         and (shown is None or self.shown(el) == shown)), None)

        return self.wait_for(find, timeout, f"{label!r} in the {tab} tab")

    def tab_set(self, tab: str, label: str, value) -> None:
        el = self.in_tab(tab, label)
        with self.cond:
            el.value = value  # the browser's own control shows what was set (viser echoes it to others only)
        self.send({"type": "GuiUpdateMessage", "uuid": el.uuid, "updates": {"value": value}})

    def tab_click(self, tab: str, label: str) -> None:
        self.click_uuid(self.in_tab(tab, label).uuid)

    def tab_markdown(self, tab: str) -> str:
        with self.cond:
            box = self._tab_container(tab)
            return "\n".join(el.props.get("_markdown", "") for el in self.gui.values()
                             if el.type == "GuiMarkdownMessage" and box and self._inside(el, box) and self.shown(el))

    def wait_tab_markdown(self, tab: str, text: str, timeout: float = 10.0) -> str:
        return self.wait_for(lambda: text in self.tab_markdown(tab) and self.tab_markdown(tab), timeout,
                             f"{text!r} in the {tab} tab")

    # ------------------------------------------------------------ the map, files

    def click_map(self, x: float, y: float, height: float = 30.0) -> None:
        """A click whose ray goes straight down onto world (x, y)."""
        self.send({"type": "ScenePointerMessage", "event_type": "click", "ray_origin": (x, y, height),
                   "ray_direction": (0.0, 0.0, -1.0), "screen_pos": ((0.5, 0.5),), "modifier": None})

    def upload(self, label: str, filename: str, content: bytes, chunk: int = 64 * 1024) -> None:
        el = self.wait_element(label)
        tid = str(_uuid.uuid4())
        parts = [content[i:i + chunk] for i in range(0, len(content), chunk)]
        self.send({"type": "FileTransferStartUpload", "source_component_uuid": el.uuid, "transfer_uuid": tid,
                   "filename": filename, "mime_type": "application/octet-stream", "part_count": len(parts),
                   "size_bytes": len(content)})
        for i, part in enumerate(parts):
            self.send({"type": "FileTransferPart", "source_component_uuid": el.uuid, "transfer_uuid": tid,
                       "part_index": i, "content": part})

    def wait_download(self, timeout: float = 30.0) -> tuple[str, bytes]:
        return self.wait_for(lambda: self.downloads and self.downloads[-1], timeout, "a file download")

    def image(self, label: str | None = None, uuid: str | None = None):
        """The RGB pixels of a GUI image element (decoded from what was sent)."""
        import cv2

        with self.cond:
            el = self.gui[uuid] if uuid else next(e for e in self.gui.values()
                                                  if e.type == "GuiImageMessage" and e.label == label)
            data = el.props.get("_data")
        if data is None:
            return None
        buf = data if isinstance(data, np.ndarray) else np.frombuffer(bytes(data), np.uint8)
        bgr = cv2.imdecode(np.asarray(buf, np.uint8), cv2.IMREAD_COLOR)
        return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def open_researcher(srv, **kw) -> ResearcherClient:
    c = ResearcherClient(srv.url, **kw).connect()
    c.click(RESEARCHER)
    c.wait_element("Sign in")
    return c


def sign_in(c: ResearcherClient, name: str = "Ada", passphrase: str = PASSPHRASE, wait: bool = True) -> None:
    c.set_value("Your name", name)
    c.set_value("Passphrase", passphrase)
    c.click("Sign in")
    if wait:
        c.wait_markdown(f"Signed in as **{name}**", timeout=15)
        c.wait_element("Open the report")  # the last tab's last control: the whole page is there
