"""The researcher page's "Studies" tab: create a study, follow it, read its report.

Creating a study plans every path it will show (:func:`app.studies.create_study`),
so it runs on the worker pool with a progress bar. The tab then shows the
study's join code (what participants type), how many participants started
and finished (refreshed every few seconds), and its report: the markdown
tables and the PNG charts of :func:`app.study_report.study_report`, in the page.
A participant who withdraws is found by the id or completion code their page
showed, and their answers deleted after a second click (as ``ganrrt study withdraw``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import viser

from app.markdown_guard import text as markdown_text
from app.researcher_data import study_csv
from app.wording import number_hint, when
from planner.limits import DEFAULT_NODES, MAX_NODES, MAX_SEED, MIN_STUDY_NODES

REFRESH_EVERY = 3.0
KIND_FOR = {"nn-rrt*": "nn-rtirl", "gan-rrt*": "gan-rtirl"}


def report_contents(store, study_id: int) -> tuple[str, list[tuple[str, np.ndarray]]]:
    """(markdown, [(chart name, RGB image)]) of a study's report."""
    from app.study_report import study_report

    with tempfile.TemporaryDirectory(prefix="ganrrt-report-") as tmp:
        rep = study_report(store, study_id, out_dir=tmp, panel=True)  # shown about 360 px wide
        charts = []
        for f in rep.files:
            if Path(f).suffix == ".png":
                bgr = cv2.imread(str(f), cv2.IMREAD_COLOR)
                if bgr is not None:
                    charts.append((Path(f).stem.replace("_", " "), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)))
    return rep.markdown, charts


def report_zip(store, study_id: int) -> tuple[str, bytes]:
    """(file name, ZIP bytes) of ``ganrrt study-report``'s files: report.md, answers.csv and the
    charts for print, in a folder study-<code>/."""
    import io
    import zipfile

    from app.study_report import study_report

    buf = io.BytesIO()
    with tempfile.TemporaryDirectory(prefix="ganrrt-report-zip-") as tmp, \
            zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        rep = study_report(store, study_id, out_dir=tmp)
        for f in rep.files:
            zf.write(f, f"study-{rep.study.code}/{Path(f).name}")
    return f"study-{rep.study.code}-report.zip", buf.getvalue()


ADD_TO = ("Turing", "Likert", "Validity")
PICK_FIRST = "Pick a scenario first, then add it."


def pick_label(row: dict) -> str:
    """A scenario in the picker: ``corridor_01_a (test; 2 synthetic, 0 teleop)``."""
    synthetic = row["demos"] - row["human_demos"]
    return f"{row['id']} ({row['split'] or 'no split'}; {synthetic} synthetic, {row['teleop_demos']} teleop)"


class StudiesTab:
    def __init__(self, app, s):
        self.app, self.s = app, s
        gui = s.client.gui
        with gui.add_folder("New study", expand_by_default=True):
            self.name = gui.add_text("Name", "")
            self.turing = gui.add_text("Turing scenarios", "",
                                       hint="Comma-separated ids; empty: 10 drawn from the test split; none: no Turing stage")
            self.likert = gui.add_text("Likert scenarios", "", hint="Comma-separated ids; empty: 5 drawn; none: no Likert stage")
            self.validity = gui.add_text("Validity scenario", "", hint="The stage-2 scenario; empty: drawn")
            # the ids were typed from memory or from another tab: pick one here and add it
            self.pick = gui.add_dropdown("Pick a scenario", ("-",),
                                         hint="Its split and demonstrations (synthetic, teleop) in brackets")
            self.add_to = gui.add_button_group("Add it to", ADD_TO)
            self.demo_source = gui.add_dropdown("Demos shown", ("synthetic", "teleop"), initial_value="synthetic")
            self.nn_model = gui.add_dropdown("NN-RRT* model", ("the app's",))
            self.gan_model = gui.add_dropdown("GAN-RRT* model", ("the app's",))
            self.seed = gui.add_number("Seed", 0, min=0, max=MAX_SEED, step=1, hint=number_hint(0, MAX_SEED, whole=True))
            self.nodes = gui.add_number("RRT nodes", DEFAULT_NODES, min=MIN_STUDY_NODES, max=MAX_NODES,
                                        step=100, hint=number_hint(MIN_STUDY_NODES, MAX_NODES, whole=True))
            self.create_btn = gui.add_button("Create the study", icon=viser.Icon.PLUS, color="green")
            self.stop_btn = gui.add_button("Stop creating it", icon=viser.Icon.PLAYER_STOP, visible=False,
                                           hint="Ends after the path being planned; nothing is stored")
            self.progress = gui.add_progress_bar(0.0, visible=False)
            self.create_md = gui.add_markdown("")
            self.others_md = gui.add_markdown("")
        self.study = gui.add_dropdown("Study", ("-",))
        self.info_md = gui.add_markdown("No study yet.")
        self.close_btn = gui.add_button("Close to new participants", icon=viser.Icon.LOCK,
                                        hint="Those who started may still finish; you can reopen it")
        self.report_btn = gui.add_button("Open the report", icon=viser.Icon.REPORT)
        self.csv_btn = gui.add_button("Download answers (CSV)", icon=viser.Icon.DOWNLOAD)
        # the report's files for print (its charts, report.md) were had only from ganrrt study-report
        # on the server's machine
        self.zip_btn = gui.add_button("Download the report (ZIP)", icon=viser.Icon.FILE_ZIP,
                                      hint="ganrrt study-report's files: report.md, answers.csv and the charts")
        with gui.add_folder("A participant withdrew", expand_by_default=False):
            gui.add_markdown("Their answers are deleted, and nothing more is stored from their browser in this "
                             "study. Type the participant id their first screen showed, or their completion code.")
            # a form: Enter in the field finds (only finds: deleting takes the button below)
            with gui.add_form(None) as self.withdraw_form:
                self.withdraw_who = gui.add_text("Participant id or code", "")
                self.withdraw_find_btn = gui.add_button("Find the participant", icon=viser.Icon.SEARCH)
            self.withdraw_md = gui.add_markdown("")
            self.withdraw_btn = gui.add_button("Delete their answers", icon=viser.Icon.TRASH, visible=False)
        self.withdrawing: tuple[int, str, str] | None = None
        """(study id, participant, the text typed) found and shown, waiting for the second click."""
        self.report_folder = gui.add_folder("Report", visible=False)
        self.report_handles: list = []
        self.report_study: int | None = None
        """The study whose report the folder shows."""
        self.study_ids: dict[str, int] = {}
        self.model_refs: dict[str, dict[str, str | None]] = {}
        self.last_refresh = 0.0
        self.creating: int | None = None
        """The key of this page's creation under way (app.creations), else None."""

        app.bind(self.create_btn, self.create)
        app.bind(self.stop_btn, self.stop_creating)
        app.bind(self.add_to, self.add_picked, "Add it to")
        app.bind(self.study, self._show_info)
        app.bind(self.close_btn, self.toggle_closed)
        app.bind(self.report_btn, self.open_report)
        app.bind(self.csv_btn, self.download_csv)
        app.bind(self.zip_btn, self.download_report)
        app.bind(self.withdraw_find_btn, self.find_withdrawing)
        app.bind(self.withdraw_form, self.find_withdrawing, "Find the participant")
        app.bind(self.withdraw_btn, self.withdraw)
        app.bind(self.withdraw_who, self._withdraw_text_changed)
        self.pick_ids: dict[str, str] = {}
        self.refresh("models")
        self.refresh("studies")
        self.refresh("scenarios")

    def refresh(self, what: str) -> None:
        store = self.app.store
        if what == "models":
            for planner, box in (("nn-rrt*", self.nn_model), ("gan-rrt*", self.gan_model)):
                kind = KIND_FOR[planner]
                active = store.active_model(kind)
                refs = {f"the app's ({active['ref']})" if active else "the app's (none yet)": None}
                for m in store.models(kind):
                    refs[m["ref"]] = m["ref"]
                self.model_refs[planner] = refs
                keep = box.value
                box.options = tuple(refs)
                if keep in refs:
                    box.value = keep
        elif what in ("scenarios", "demos"):
            # the labels count the demonstrations in use: an exclusion, an import or a drive changes
            # them (they followed new scenarios only, a QA pass). The test split first: a study draws
            # from it by default (no learned model trained on its scenarios).
            rows = sorted(store.scenario_summaries(), key=lambda r: (r["split"] != "test", r["id"]))
            kept_id = self.pick_ids.get(self.pick.value)
            self.pick_ids = {pick_label(r): r["id"] for r in rows}
            self.pick.options = ("-",) + tuple(self.pick_ids)
            back = next((label for label, sid in self.pick_ids.items() if sid == kept_id), None)
            if back is not None and self.pick.value != back:
                self.pick.value = back  # the same scenario, under its new count
        elif what == "studies":
            studies = store.studies()
            keep = self.study_ids.get(self.study.value)
            self.study_ids = {f"{st['code']}: {st['name']}": st["id"] for st in studies}
            self.study.options = tuple(self.study_ids) or ("-",)
            back = next((k for k, v in self.study_ids.items() if v == keep), None)
            if back is None and self.study_ids:
                back = list(self.study_ids)[-1]
            if back is not None:
                self.study.value = back
            self._show_info(studies)
            self._show_others()

    # ------------------------------------------------------------ creating

    def add_picked(self) -> None:
        sid = self.pick_ids.get(self.pick.value)
        if sid is None:
            self.create_md.content = PICK_FIRST
            return
        if self.create_md.content == PICK_FIRST:
            self.create_md.content = ""  # it stayed under the form after the adds that followed (a QA pass)
        field = {"Turing": self.turing, "Likert": self.likert, "Validity": self.validity}[self.add_to.value]
        if field is self.validity:
            field.value = sid  # one scenario
            return
        from app.studies import scenario_list

        ids = scenario_list(field.value) or []  # ("none", no such stage, becomes this one scenario)
        if sid not in ids:
            field.value = ", ".join([*ids, sid])

    def _show_others(self) -> None:
        """The creations under way that are not this page's (another researcher's, or this page's before a
        reload): the form is empty again, and a second Create stored a second study (a QA pass)."""
        mine = self.creating
        others = [c for key, c in self.app.creations.running_items() if key != mine]
        self.others_md.content = "\n\n".join(
            f"A study is being created: **{markdown_text(c.name)}**, by {markdown_text(c.by)} since "
            f"{time.strftime('%H:%M', time.localtime(c.started))} ({c.progress} when this was written). It "
            "appears in the Study list once stored." for c in others)

    def stop_creating(self) -> None:
        if self.creating is not None:
            self.app.creations.stop(self.creating)
            self.create_md.content = "Stopping after the path being planned..."

    def create(self) -> None:
        if self.creating is not None:
            self.create_md.content = "A study is being created already; wait for it."
            return
        from app.studies import CREATE_LABELS, StudyError, create_study, creation_notes, in_words_of, scenario_list
        from app.study_creations import CreationStopped

        name = self.name.value.strip()
        if not name:
            self.create_md.content = "**Give the study a name.**"
            return
        kwargs = dict(name=name, turing_scenarios=scenario_list(self.turing.value),
                      likert_scenarios=scenario_list(self.likert.value),
                      validity_scenario=(self.validity.value.strip() or None),
                      models={"nn-rrt*": self.model_refs["nn-rrt*"].get(self.nn_model.value),
                              "gan-rrt*": self.model_refs["gan-rrt*"].get(self.gan_model.value)},
                      demo_source=self.demo_source.value, seed=int(self.seed.value), nodes=int(self.nodes.value))
        # (registered last: from here on, work()'s finally ends it)
        begun = self.app.creations.begin(name, self.s.researcher)
        if begun is None:
            self.create_md.content = (f"**A study named {markdown_text(name)} is being created already** (see "
                                      "below); give this one another name, or wait for it.")
            self._show_others()
            return
        key, _creation = begun
        self.app.data_changed(None, "studies")  # the other pages say it is under way
        self.creating = key
        self.create_btn.disabled = True
        self.stop_btn.visible = True
        self.progress.value = 0.0
        self.progress.visible = True
        self.progress.animated = True
        self.create_md.content = "Planning every path the study will show..."
        s, generation = self.s, self.s.generation

        def progress(done, total, label):
            self.app.creations.checkpoint(key, f"planning {done} of {total}")  # raises when asked to stop
            if not s.lock.acquire(timeout=0.2):
                return
            try:
                if s.generation == generation and not s.closed:
                    self.progress.value = float(min(100.0, 100.0 * done / max(1, total)))
                    self.create_md.content = f"Planning {done} of {total}: {label}..."
            finally:
                s.lock.release()

        def finish():
            self.creating = None
            self.create_btn.disabled = False
            self.stop_btn.visible = False
            self.progress.animated = False

        def done(study):
            finish()
            self.progress.value = 100.0
            self.create_md.content = (f"**Study created. Join code: {study.code}** (participants type it on the "
                                      f"first screen). {len(study.turing_scenarios)} Turing and "
                                      f"{len(study.likert_scenarios)} Likert scenarios, validity scenario "
                                      f"{study.validity_scenario}."
                                      # (not capitalised: a note may begin with a scenario id)
                                      + "".join(f"\n\n**Note:** {note}."
                                                for note in creation_notes(self.app.store, study)))
            self.app.data_changed(self.s, "studies")
            label = next((k for k, v in self.study_ids.items() if v == study.id), None)
            if label:
                self.study.value = label
                self._show_info()

        def failed(e):
            finish()
            self.progress.visible = False
            if isinstance(e, CreationStopped):
                self.create_md.content = "**Not created:** stopped, as asked; nothing was stored."
                return
            why = in_words_of(str(e), CREATE_LABELS) if isinstance(e, (StudyError, ValueError)) \
                else f"{type(e).__name__}: {e}"
            self.create_md.content = f"**Not created:** {why}"

        def work():
            try:
                return create_study(self.app.store, progress=progress, **kwargs)
            finally:
                self.app.creations.end(key)
                self.app.data_changed(None, "studies")  # every page's line of creations under way

        self.app.background(self.s, work, done, failed, long=True)

    # ------------------------------------------------------------ one study

    def _current(self, studies=None) -> dict | None:
        sid = self.study_ids.get(self.study.value)
        if sid is None:
            return None
        studies = studies if studies is not None else self.app.store.studies()
        return next((st for st in studies if st["id"] == sid), None)

    def _show_info(self, studies=None) -> None:
        st = self._current(studies if isinstance(studies, list) else None)
        self.report_btn.disabled = self.csv_btn.disabled = self.zip_btn.disabled = self.close_btn.disabled = st is None
        if self.report_study is not None and (st is None or st["id"] != self.report_study):
            self._hide_report()  # another study chosen: its report is not that one's
        if self.withdrawing is not None and (st is None or st["id"] != self.withdrawing[0]):
            self._forget_withdrawing("")  # found in another study: the second click must not delete here
        if st is None:
            self.info_md.content = "No study yet."
            return
        cfg = st["config"]
        models = ", ".join(f"{p} = {m['ref']}" for p, m in (cfg.get("models") or {}).items() if m) or "none"
        closed = st["closed_at"] is not None
        label = "Reopen to new participants" if closed else "Close to new participants"
        if self.close_btn.label != label:
            self.close_btn.label = label
            self.close_btn.icon = viser.Icon.LOCK_OPEN if closed else viser.Icon.LOCK
        status = (f"**Closed** to new participants since {when(st['closed_at'])} (those who started may finish)"
                  if closed else "**Open**: participants join with the code")
        self.info_md.content = (
            f"### Join code: {st['code']}\n\n**{markdown_text(st['name'])}**, "
            f"created {when(st['created_at'])}.\n\n"
            f"{status}. Participants: **{st['participants_started']} started, "
            f"{st['participants_finished']} finished.**\n\n"
            f"Turing: {', '.join(cfg.get('turing_scenarios', [])) or '-'}; Likert: "
            f"{', '.join(cfg.get('likert_scenarios', [])) or '-'}; validity: {cfg.get('validity_scenario')}; "
            f"{cfg.get('demo_source')} demos; models: {models}.")
        self.last_refresh = time.monotonic()

    def tick(self, now: float, snapshot) -> None:
        if now - self.last_refresh >= REFRESH_EVERY and self.study_ids:
            self._show_info()

    def toggle_closed(self) -> None:
        st = self._current()
        if st is None:
            return
        # what the button said when clicked, not a toggle of the stored state: a page that
        # had not yet seen another researcher close the study would have reopened it
        self.app.store.set_study_closed(st["id"], self.close_btn.label.startswith("Close"))
        self._show_info()
        if self.report_study == st["id"]:
            self.open_report()  # the report says open or closed: made again, not left contradicting the line above

    # ------------------------------------------------------------ withdrawal

    def _forget_withdrawing(self, message: str) -> None:
        self.withdrawing = None
        self.withdraw_btn.visible = False
        self.withdraw_md.content = message

    def _withdraw_text_changed(self) -> None:
        if self.withdrawing is not None and self.withdraw_who.value.strip() != self.withdrawing[2]:
            self._forget_withdrawing("")  # the second click deletes only whom the page shows

    def find_withdrawing(self) -> None:
        """First click: show whom the text names, with what is stored of them."""
        st = self._current()
        who = self.withdraw_who.value.strip()
        if st is None or not who:
            self._forget_withdrawing("**Choose a study and type a participant id or completion code.**")
            return
        found = self.app.store.find_participant(st["id"], who)
        shown = markdown_text(who[:60])
        if found is None:
            gone = self.app.store.withdrawal(st["id"], who)
            self._forget_withdrawing(f"**{shown} withdrew already** ({when(gone)}); their answers are deleted."
                                     if gone is not None else
                                     f"**Study {st['code']} has no participant {shown}.** Check the id or code.")
            return
        self.withdrawing = (st["id"], found["participant"], who)
        done = f"finished {when(found['completed_at'])}" if found["completed_at"] else "not finished"
        self.withdraw_md.content = (f"Participant **{markdown_text(found['participant'])}** of study {st['code']}: "
                                    f"started {when(found['started_at'])}, {done}, "
                                    f"{found['answers']} answer(s) stored. Delete them?")
        self.withdraw_btn.visible = True

    def withdraw(self) -> None:
        """Second click: delete the participant found by the first (one transaction)."""
        from storage.store import StoreError

        if self.withdrawing is None:
            return
        study_id, participant, _ = self.withdrawing
        try:
            _, n = self.app.store.withdraw_participant(study_id, participant)
        except StoreError as e:
            self._forget_withdrawing(f"**Not withdrawn:** {markdown_text(str(e))}")
            return
        self._forget_withdrawing(f"Participant **{markdown_text(participant)}** withdrawn: {n} answer(s) deleted; "
                                 "the report leaves them out.")
        self.withdraw_who.value = ""
        self._show_info()
        if self.report_study == study_id:
            self.open_report()  # made again without them

    def _hide_report(self) -> None:
        for h in self.report_handles:
            h.remove()
        self.report_handles = []
        self.report_folder.visible = False
        self.report_study = None

    def open_report(self) -> None:
        sid = self.study_ids.get(self.study.value)
        if sid is None:
            return
        self.report_btn.disabled = True

        def done(res):
            markdown, charts = res
            self.report_btn.disabled = False
            if self.study_ids.get(self.study.value) != sid:
                return  # another study was chosen while it was made
            for h in self.report_handles:
                h.remove()
            self.report_study = sid
            gui = self.s.client.gui
            with self.report_folder:
                self.report_handles = [gui.add_markdown(markdown)]
                for label, img in charts:
                    self.report_handles.append(gui.add_image(img, label=label, format="png"))
            self.report_folder.visible = True

        def failed(e):
            self.report_btn.disabled = False
            self.info_md.content += f"\n\n**No report:** {e}"

        self.app.background(self.s, lambda: report_contents(self.app.store, sid), done, failed)

    def download_report(self) -> None:
        self._send(report_zip)

    def download_csv(self) -> None:
        self._send(study_csv)

    def _send(self, make) -> None:
        """The chosen study's file, ``make(store, study id) -> (name, bytes)``, made off the session's lock."""
        sid = self.study_ids.get(self.study.value)
        if sid is None:
            return
        self.app.background(self.s, lambda: make(self.app.store, sid),
                            lambda res: self.s.client.send_file_download(res[0], res[1], save_immediately=True))
