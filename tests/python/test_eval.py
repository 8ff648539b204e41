"""`excavision eval` / `pipeline.evaluate`: the paper Table 1 errors and BOP MSSD, checked with
results whose errors are known by construction, and MSSD against closed forms and brute force."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import excavision as ev
from excavision import io
from excavision.pipeline import evaluate, mssd

CAT = ev.Catalog.builtin()


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def test_mssd_closed_forms():
    m = CAT["shell-90"]
    R = _rot([0.3, -0.5, 0.8], 1.1)
    t = np.array([10.0, -20.0, 700.0])
    e = np.array([1.0, -2.0, 2.0])
    assert mssd(m, R, t + e, R, t) == pytest.approx(3.0, abs=1e-9)  # a translation moves every point by |e|
    # roll about the model axis is a symmetry: no error, whatever the angle
    for beta in (0.3, 2.0, -2.9):
        assert mssd(m, R @ _rot([0, 0, 1], beta), t, R, t) < 1e-6
    # a flip of the axis about the model centre: vertex (r, z) lands at L - z, on the far side
    # of the axis for some meridian whatever the roll, so the error is max sqrt((L - 2z)² + 4r²)
    Rf = R @ _rot([1, 0, 0], math.pi)
    tf = t + R[:, 2] * m.length_mm
    prof = np.asarray(m.profile)
    expected = np.sqrt((m.length_mm - 2 * prof[:, 0]) ** 2 + 4 * prof[:, 1] ** 2).max()
    assert mssd(m, Rf, tf, R, t) == pytest.approx(expected, rel=0.003)


def test_mssd_matches_brute_force():
    rng = np.random.default_rng(3)
    m = CAT.models[0]
    prof = np.asarray(m.profile)
    a = np.radians(np.arange(0, 360, 1.0))
    V = np.c_[np.repeat(prof[:, 1], len(a)) * np.cos(np.tile(a, len(prof))),
              np.repeat(prof[:, 1], len(a)) * np.sin(np.tile(a, len(prof))), np.repeat(prof[:, 0], len(a))]
    for _ in range(4):
        R = _rot(rng.normal(size=3), rng.uniform(0, np.pi))
        t = rng.normal(0, 100, 3)
        Re = R @ _rot(rng.normal(size=3), rng.uniform(0, 0.2))
        te = t + rng.normal(0, 5, 3)
        gt = V @ R.T + t
        brute = min(np.linalg.norm((V @ _rot([0, 0, 1], b).T) @ Re.T + te - gt, axis=1).max()
                    for b in np.radians(np.arange(0, 360, 0.25)))
        ours = mssd(m, Re, te, R, t)
        assert ours == pytest.approx(brute, abs=0.3), (ours, brute)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval") / "ds"
    ev.sim.write_simulated_dataset(root, "paper", 1, seed=2, stereo=False)
    return root


def _rows(ds, shift=np.zeros(3), skip_condition=None, wrong_type_condition=None):
    rows = []
    for rec in ds.images:
        for g in rec.gt:
            cond = g.info.get("condition")
            if cond == skip_condition:
                continue
            obj = g.obj_id
            if cond == wrong_type_condition:
                obj = next(m.id for m in CAT.models if m.id != g.obj_id)
            # shift the model centre by `shift` (world) = shift the camera-frame t by R_w2c shift
            t = np.asarray(g.t) + np.asarray(rec.camera.R_w2c) @ shift
            rows.append(io.ResultRow(rec.scene_id, rec.im_id, obj, 1.0, np.asarray(g.R), t, 0.5))
    return rows


def test_evaluate_recovers_known_errors(dataset, tmp_path):
    ds = io.read_dataset(dataset)
    io.write_results_csv(tmp_path / "exact.csv", _rows(ds))
    table = evaluate(dataset, tmp_path / "exact.csv")
    assert table["all"]["found"] == table["all"]["objects"] == sum(len(r.gt) for r in ds.images)
    assert table["all"]["type_accuracy"] == 1.0 and table["all"]["false_detections"] == 0
    for k in ("dx", "dy", "dz", "dphi", "dtheta"):
        assert table["all"][f"max_{k}"] < 1e-6
    assert table["all"]["mssd_max_mm"] < 1e-6
    shift = np.array([1.0, -2.0, 2.0])
    io.write_results_csv(tmp_path / "shift.csv", _rows(ds, shift))
    table = evaluate(dataset, tmp_path / "shift.csv")
    for k, v in zip(("dx", "dy", "dz"), shift):
        assert table["all"][f"rms_{k}"] == pytest.approx(abs(v), abs=1e-6)
    assert table["all"]["mssd_mean_mm"] == pytest.approx(3.0, abs=1e-6)


def test_eval_cli_writes_null_for_conditions_without_matches(dataset, tmp_path):
    ds = io.read_dataset(dataset)
    io.write_results_csv(tmp_path / "r.csv", _rows(ds, skip_condition=4, wrong_type_condition=2))
    exe = str(Path(sys.executable).with_name("excavision"))
    r = subprocess.run([exe, "eval", str(dataset), str(tmp_path / "r.csv"), "--out", str(tmp_path / "t.json")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    t = json.loads((tmp_path / "t.json").read_text())
    assert t["4"]["found"] == 0 and t["4"]["missed"] == t["4"]["objects"] > 0
    assert t["4"]["rms_dx"] is None and t["4"]["mssd_mean_mm"] is None and t["4"]["type_accuracy"] is None
    assert t["2"]["type_accuracy"] == 0.0 and t["1"]["type_accuracy"] == 1.0
