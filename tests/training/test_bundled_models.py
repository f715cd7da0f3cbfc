"""The shipped models: a fresh database gets one model per method, active,
and every learned planner plans with it out of the box."""

from __future__ import annotations

import json

from app.cli import main
from planner.features import feature_params_dict, feature_params_mismatch
from storage.store import BUNDLED_DIR, Store

KINDS = ("rtirl", "nn-rtirl", "gan-rtirl")


def test_bundled_models_are_loaded_active_and_plan(tmp_path, capsys):
    files = sorted(p.stem for p in (BUNDLED_DIR / "models").glob("*.json"))
    assert files == sorted(KINDS)
    db = tmp_path / "fresh.db"
    for planner in ("rtirl", "nn-rrt*", "gan-rrt*"):
        out = tmp_path / f"{planner.replace('*', 's')}.json"
        assert main(["--db", str(db), "plan", "hall_03_b", "--planner", planner, "--nodes", "2000",
                     "--out", str(out)]) == 0
        obj = json.loads(out.read_text())
        assert obj["model"] == {"rtirl": "rtirl:1", "nn-rrt*": "nn-rtirl:1", "gan-rrt*": "gan-rtirl:1"}[planner]
        assert len(obj["path"]) > 10
    with Store(db) as s:
        models = s.models()
        assert sorted(m["kind"] for m in models) == sorted(KINDS)
        assert all(m["active"] for m in models)
        # trained on the features this code computes (a stale bundle would be refused at planning)
        for kind in KINDS:
            assert feature_params_mismatch(s.active_model(kind)["params"].get("feature_params")) == {}, kind
        gan = s.active_model("gan-rtirl")
        assert gan["metrics"]["test_homotopy_rate"] > 0.5 and len(gan["training_demos"]) > 100
        assert gan["log"] and "disc/acc" in gan["log"][0]
        # loading the bundle again adds nothing
        assert s.load_bundled().models_added == []
    capsys.readouterr()
    # the listing shows each model's stored key metrics, and says what the test columns measured
    assert main(["--db", str(db), "models"]) == 0
    listing = capsys.readouterr().out.splitlines()
    assert listing[0].split()[:7] == ["model", "id", "active", "epochs", "best", "train", "hom"]
    rows = {line.split()[0]: line.split() for line in listing[1:4]}
    assert sorted(rows) == ["gan-rtirl:1", "nn-rtirl:1", "rtirl:1"]
    mt = gan["metrics"]
    assert rows["gan-rtirl:1"][1:7] == [str(gan["id"]), "yes", str(mt["epochs"]), str(mt["best_epoch"]),
                                        f"{mt['train_homotopy']:.1%}", f"{mt['test_homotopy_rate']:.1%}"]
    assert rows["gan-rtirl:1"][-1] == str(len(gan["training_demos"]))
    assert "the test split planned 3 times per scenario when the model was registered" in " ".join(listing)


def test_a_database_with_models_of_older_features_switches_to_the_bundled_ones(tmp_path):
    """An existing database whose active models were trained before the
    feature definitions changed cannot plan with them; loading the (changed)
    bundle makes the bundled models active, and keeps a current active model."""
    db = tmp_path / "old.db"
    with Store(db) as s:
        s.import_folder(BUNDLED_DIR, origin="bundled")
        gan_file = BUNDLED_DIR / "models" / "gan-rtirl.json"
        obj = json.loads(gan_file.read_text())
        stale = {**obj["params"], "feature_params": {**feature_params_dict(), "group_space": True}}
        old_id, _ = s.save_model("gan-rtirl", stale, b"old weights", [], [], {})
        s.set_active_model(old_id)
        current = s.save_model("nn-rtirl", obj["params"], b"current weights", [], [], {})[0]
        s.set_active_model(current)
        added = s.load_bundled().models_added
        assert sorted(added) == ["gan-rtirl:2", "nn-rtirl:2", "rtirl:1"]
        assert s.active_model("gan-rtirl")["ref"] == "gan-rtirl:2"      # the stale one is replaced
        assert s.active_model("nn-rtirl")["id"] == current               # a current one stays
        assert s.model(old_id)["weights"] == b"old weights"              # and nothing is deleted
    assert main(["--db", str(db), "plan", "hall_03_b", "--planner", "gan-rrt*", "--nodes", "1000",
                 "--out", str(tmp_path / "g.json")]) == 0


def test_a_models_demonstrations_say_whose_where_not_all():
    """A model learnt from one volunteer is tested on that volunteer's test demos only: beside the
    others its test columns were not alike, and the tables did not say so (a QA pass)."""
    from app.researcher_training import model_metrics_table
    from app.wording import demos_learnt_from

    def model(train):
        return {"id": 4, "ref": "rtirl:2", "kind": "rtirl", "active": False, "metrics": {},
                "training_demos": [1, 2, 3], "params": {"train": train}}

    assert demos_learnt_from(model({"source": "all"})) == "3"
    assert demos_learnt_from(model({"source": "all", "volunteer": "v07"})) == "3 (volunteer v07's)"
    assert demos_learnt_from(model({"source": "teleop"})) == "3 (teleop)"
    assert demos_learnt_from(model({"source": "all", "data_dir": "/data/lab"})) == "3 (folder)"
    assert demos_learnt_from({"training_demos": [1], "params": {}}) == "1"  # a bundled model: no train params
    table = model_metrics_table([model({"source": "all", "volunteer": "v_07"})])
    assert r"| 3 \(volunteer v\_07's\) |" in table  # (escaped: shown as typed) and "is tested on those of the test scenarios only" in table


def test_every_cost_has_the_floor_the_models_were_trained_with():
    """A bare LinearFeatureCost (the benchmarks', a script's own weights) had a floor of 0.01
    where RTIRL, the networks and a stored model without one have 0.05: the same weights planned
    another cost."""
    from planner.costs import DEFAULT_FLOOR, LinearFeatureCost
    from training.networks import CostNet
    from training.rtirl import FLOOR

    bundled = {json.loads(p.read_text())["kind"]: json.loads(p.read_text()) for p in
               sorted((BUNDLED_DIR / "models").glob("*.json"))}
    assert {rec["params"]["floor"] for rec in bundled.values()} == {DEFAULT_FLOOR}
    assert LinearFeatureCost([0.2] * 5).floor == FLOOR == CostNet().floor == DEFAULT_FLOOR == 0.05


def test_the_pages_models_table_rounds_as_ganrrt_models_does(tmp_path, capsys):
    """The page rounded to whole percents where `ganrrt models` gives one decimal: an 82.7% test
    rate read as the 82.9% train rate beside it (83% | 83%), a QA pass."""
    from app.researcher_training import model_metrics_table

    db = tmp_path / "m.db"
    assert main(["--db", str(db), "models"]) == 0
    printed = capsys.readouterr().out
    with Store(db) as s:
        models = s.models()
    table = model_metrics_table(models)
    for m in models:
        train, test = m["metrics"]["train_homotopy"], m["metrics"]["test_homotopy_rate"]
        line = next(ln for ln in printed.splitlines() if ln.startswith(m["ref"] + " "))
        assert f" {train:.1%} " in line and f" {test:.1%} " in line, line
        assert f"| {train:.1%} | {test:.1%} |" in table, table
