"""The designer's run on a user's cloud, the pick's dense hazard rule, ``--index`` in a run,
and the error paths of ``falcon-twin design`` (bounds, rules, front files, index, cloud)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import strict_json

from falcon_twin.cli import main
from falcon_twin.data import save_cloud, synthetic_cloud, to_base_frame
from falcon_twin.data.cloud import PoseCloud
from falcon_twin.optimize.design import DesignSpaceError, load_space
from falcon_twin.optimize.design.problem import DesignTable, Settings
from falcon_twin.optimize.design.robustness import case_clouds, robustness
from falcon_twin.params import FalconParams


def _tracked(patients) -> PoseCloud:
    """Patients of the SYNTHETIC cloud as a tracked (non-synthetic) cloud, as a user's."""
    c = synthetic_cloud()
    m = np.isin(c.patient, patients)
    return PoseCloud(c.time[m], c.position[m], c.quaternion[m], c.patient[m], False, "")


def _bounds(tmp_path, **changes) -> str:
    b = {"a": [60, 150], "b": [100, 300], "d": [10, 30], "r": [40, 150], "pv0": [20, 100],
         "z": [100, 300], **changes}
    f = tmp_path / "b.toml"
    f.write_text("[bounds]\n" + "".join(f"{k} = {v!r}\n" for k, v in b.items()))
    return str(f)


# -- robustness on the user's cloud ------------------------------------------------------
def test_robustness_cases_come_from_the_users_cloud():
    one, three = _tracked([3]), _tracked([3, 7, 12])
    cases, notes = case_clouds(one)
    labels = [lab for lab, _ in cases]
    assert len(labels) == 26 and all(lab.startswith("moved") for lab in labels)
    assert all(len(xyz) == len(one) for _, xyz in cases)
    assert any("one patient" in n and "leave-one-patient-out" in n for n in notes)
    cases, notes = case_clouds(three)
    groups = [lab.split()[0] for lab, _ in cases]
    assert groups.count("bootstrap") == 5 and groups.count("seed") == 0
    held = [(lab, len(xyz)) for lab, xyz in cases if lab.endswith("left out")]
    assert [lab for lab, _ in held] == [f"patient {p} left out" for p in (3, 7, 12)]
    assert sum(n for _, n in held) == len(three)
    assert any("bootstrap" in n for n in notes)
    p = FalconParams.preset("optimized").replace(mount_z=0.145)
    out = robustness(load_space(), Settings(hazard_samples=64), p, cloud=one)
    assert out["seeds"] == out["bootstrap"] == out["leave_one_patient_out"] == []
    assert out["summary"]["leave_one_patient_out"] is None and len(out["placement"]) == 26
    json.dumps(out, allow_nan=True)


def test_design_run_uses_the_users_cloud_and_saves_index_with_maps(tmp_path):
    # falcon-twin design --cloud one_patient.csv: no synthetic patient may appear in the
    # robustness cases; --index K in a run writes the toml, the maps and Fig 12. About 8 s.
    from falcon_twin.experiments import design

    one = _tracked([3])
    out = tmp_path / "d"
    log = io.StringIO()
    summary = design.run_experiment(FalconParams.preset("original"), cloud=one, designs=40,
                                    pop=20, focus=0, progress=False, out=out, spacing=0.02,
                                    index=0, stream=log)
    files = sorted(out.glob("*.json"))
    assert {"pick.json", "front.json", "summary.json"} <= {f.name for f in files}
    for f in files:  # strict JSON: no NaN or Infinity anywhere (json.loads would take them)
        strict_json.load(f)
    rob = json.loads((out / "pick.json").read_text())["robustness"]
    assert rob["leave_one_patient_out"] == [] and rob["seeds"] == []
    assert [c["poses"] for c in rob["placement"]] == [len(one)] * 26
    assert summary["failed"] is None and summary["front_size"] > 0
    assert "cannot be done: the cloud has one patient (3)" in log.getvalue()
    for f in ("design_0.toml", "maps_design_0.png", "fig12_design_0.png"):
        assert (out / f).stat().st_size > 0, f


# -- the dense hazard rule of the pick ------------------------------------------------------
def test_pick_skips_a_candidate_that_fails_the_dense_hazard_check():
    # Table 1's original with its ranges has other-mode configurations within its ranges at the
    # cloud's edge (docs/optimisation.md); the optimized preset's 150 deg knee stop has none.
    from falcon_twin.optimize.design.report import first_hazard_free

    space = load_space()
    X = np.stack([space.vector(FalconParams.preset(n), 0.1) for n in ("original", "optimized")])
    front = DesignTable({n: X[:, j] for j, n in enumerate(space.names)})
    xyz, _ = to_base_frame(synthetic_cloud())
    k, hazard, rejected = first_hazard_free(space, front, [0, 1], xyz, 0.025, dense=250_000)
    assert k == 1 and hazard["hazard_dense_other_mode"] == 0
    assert [r["index"] for r in rejected] == [0] and rejected[0]["hazard_dense_other_mode"] > 0
    assert "other assembly mode" in rejected[0]["reason"]
    k, hazard, rejected = first_hazard_free(space, front, [0], xyz, 0.025, dense=250_000)
    assert k is None and hazard is None and len(rejected) == 1


def test_design_run_without_a_hazard_free_candidate_fails(tmp_path, monkeypatch, capsys):
    # every candidate rejected by the dense check: FAILED with the reason, exit 1, no pick
    from falcon_twin.experiments import design

    def none_pass(space, front, order, *args, **kw):
        return None, None, [{"index": int(i), "reason": "test: other mode"} for i in order[:2]]

    monkeypatch.setattr(design, "first_hazard_free", none_pass)
    out = tmp_path / "d"
    rc = main(["design", "--designs", "40", "--pop", "20", "--focus", "0", "--no-robustness",
               "--quiet", "--index", "0", "--workspace-spacing", "20", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 1 and "FAILED: none of the" in text
    assert not (out / "pick.toml").exists() and not (out / "pick.json").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed"] and summary["pick"] is None and summary["pick_rejected"]
    front = json.loads((out / "front.json").read_text())
    assert front["pick"] is None and front["failed"] == summary["failed"]
    assert (out / "design_0.toml").exists()  # --index K: the front's design, pick or not


# -- error paths: exit 2, one line naming the file, the key and the problem --------------
def _error(argv, capsys, *, one_line: bool = True) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("falcon-twin design: error: "), err
    assert err.count("\n") == 1 or not one_line, err
    return err


@pytest.mark.parametrize("change,words", [
    ({"a": [150, 60]}, ["b.toml", "bounds of a", "150 mm..60 mm"]),
    ({"b": [-10, 300]}, ["b.toml", "b must stay positive", "-10 mm"]),
    ({"knee_max": [10, 400]}, ["b.toml", "knee_max", "15 deg", "180 deg", "10 deg..400 deg"]),
    ({"knee_max": [120, 181]}, ["knee_max", "181 deg"]),
    ({"z": [-50, 400]}, ["b.toml", "z must be >= 0 mm", "-50 mm", "behind the plate"]),
])
def test_bad_bounds_exit_2_naming_file_key_and_units(tmp_path, capsys, change, words):
    err = _error(["design", "--bounds", _bounds(tmp_path, **change), "--designs", "20",
                  "--pop", "20", "--out", str(tmp_path / "d")], capsys)
    for w in words:
        assert w in err, (w, err)
    assert not (tmp_path / "d").exists()  # refused before anything runs


@pytest.mark.parametrize("rule,words", [
    ('hub_clearance_mm = "x"', ["[rules] hub_clearance_mm", "positive number in mm", "'x'"]),
    ("rod_clearance_mm = -3", ["[rules] rod_clearance_mm", "-3"]),
    ("density_a_kg_per_m = true", ["density_a_kg_per_m", "kg/m", "True"]),
    ('probe = "yes"', ["[rules] probe must be true or false", "'yes'"]),
])
def test_bad_rules_name_the_file_and_the_key(tmp_path, rule, words):
    f = tmp_path / "r.toml"
    f.write_text(open(_bounds(tmp_path)).read() + f"[rules]\n{rule}\n")
    with pytest.raises(DesignSpaceError) as exc:
        load_space(f)
    msg = str(exc.value)
    assert msg.startswith(str(f)), msg
    for w in words:
        assert w in msg, (w, msg)


def test_a_zero_z_and_knee_within_the_stops_are_accepted(tmp_path):
    space = load_space(_bounds(tmp_path, z=[0, 300], knee_max=[16, 180]))
    assert space.bounds["z"][0] == 0.0 and np.isclose(np.degrees(space.bounds["knee_max"][1]),
                                                      180.0)


def test_corrupt_front_file_and_index_errors(tmp_path, capsys):
    bad = tmp_path / "front.json"
    bad.write_text('{"front": [1, 2')
    err = _error(["design", "--front", str(bad), "--index", "0", "--out", str(tmp_path)],
                 capsys)
    assert str(bad) in err and "not a front file" in err and "JSON" in err
    bad.write_text('{"front": []}')
    err = _error(["design", "--front", str(bad), "--index", "0", "--out", str(tmp_path)],
                 capsys)
    assert str(bad) in err and "'space_toml'" in err
    # an index no run of this size can reach: refused before the run
    out = tmp_path / "d"
    err = _error(["design", "--designs", "40", "--pop", "20", "--focus", "0",
                  "--no-robustness", "--index", "999", "--out", str(out)], capsys)
    assert "999" in err and "0..39" in err and not out.exists()


def test_index_beyond_the_front_fails_right_after_the_search(tmp_path, capsys):
    # the front's size is known after the search: the error names the range, front.json is
    # kept (for --front FILE --index K), and nothing after the search (pick, maps) runs
    out = tmp_path / "d"
    err = _error(["design", "--designs", "40", "--pop", "20", "--focus", "0",
                  "--no-robustness", "--quiet", "--index", "39", "--out", str(out)], capsys)
    front = json.loads((out / "front.json").read_text())
    n = len(front["front"])
    assert n < 40 and f"index 39 is not on the front (0..{n - 1}" in err
    assert front["pick"] is None and not (out / "pick.toml").exists()
    err = _error(["design", "--front", str(out / "front.json"), "--index", "39", "--out",
                  str(out)], capsys)
    assert f"index 39 is not on the front (0..{n - 1}" in err
    err = _error(["design", "--designs", "20", "--pop", "40", "--out", str(out / "e")], capsys)
    assert "designs 20, pop 40" in err and not (out / "e").exists()


def test_strict_cloud_refuses_duplicated_times(tmp_path, capsys):
    c = _tracked([3])
    t = c.time.copy()
    t[5] = t[4]  # a duplicated time within patient 3
    f = save_cloud(PoseCloud(t, c.position, c.quaternion, c.patient, False, ""),
                   tmp_path / "dup.csv")
    err = _error(["design", "--cloud", str(f), "--strict-cloud", "--designs", "20", "--pop",
                  "20", "--out", str(tmp_path / "d")], capsys, one_line=False)
    assert "dup.csv" in err and "line 7: patient 3 time 0.4 s duplicates line 6" in err
    assert not (tmp_path / "d").exists()
