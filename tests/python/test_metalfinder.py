"""Metal-finder fusion (issue 8): physics against closed forms, planning, fusion decisions and
Monte-Carlo rates with fixed seeds (gain error ±50 %, soil offset, drift, 2-5 mm robot position
error, clutter dipoles in part of the trials)."""
from __future__ import annotations

import numpy as np
import pytest

import excavision as ev
from excavision import metalfinder as mf
from excavision.metalfinder.hypotheses import tangent_basis
from excavision.metalfinder.physics import loop_field, polarizability

CAT = ev.Catalog.builtin()
SHELL = CAT[1]
DET = mf.Detector()
COV = np.diag([9.0, 9.0, 9.0, 4e-4, 4e-4])  # vision: 3 mm, 1.1 deg


# ------------------------------------------------------------------------------------ physics
def test_exact_loop_field_matches_biot_savart_and_closed_form_on_axis():
    rng = np.random.default_rng(0)
    coils, pts = rng.normal(0, 0.1, (6, 3)), rng.normal(0, 0.3, (9, 3))
    exact = loop_field(coils, pts, 0.1)
    oracle = loop_field(coils, pts, 0.1, segments=4000)
    assert np.abs(exact - oracle).max() < 1e-5 * np.abs(oracle).max()
    z = np.linspace(0.01, 1.0, 7)
    on_axis = loop_field(np.zeros((1, 3)), np.c_[np.zeros(7), np.zeros(7), z], 0.1)[0]
    np.testing.assert_allclose(on_axis[:, 2], 0.01 / (2 * (0.01 + z**2) ** 1.5), rtol=1e-12)
    np.testing.assert_allclose(on_axis[:, :2], 0, atol=1e-12)


def test_far_field_slope_is_minus_six():
    det = mf.Detector(coil_radius_mm=20.0)
    d = np.geomspace(400, 4000, 12)
    v = np.array([det.unit_response(np.zeros((1, 3)), mf.TargetModel.sphere([0, 0, -x], 1e-3))[0] for x in d])
    slope = np.polyfit(np.log(d[-6:]), np.log(v[-6:]), 1)[0]
    assert slope == pytest.approx(-6.0, abs=0.1)


def test_reciprocity():
    rng = np.random.default_rng(1)
    target = mf.TargetModel.shell([0, 0, -150], rng.normal(size=3), 285.0, 1.2e-2, 3e-3)
    tx, rx = rng.normal(0, 200, (20, 3)), rng.normal(0, 200, (20, 3))
    tx[:, 2] = rx[:, 2] = 50.0
    np.testing.assert_allclose(DET.bistatic_unit_response(tx, rx, target), DET.bistatic_unit_response(rx, tx, target),
                               rtol=1e-12)
    np.testing.assert_allclose(DET.bistatic_unit_response(tx, tx, target), DET.unit_response(tx, target), rtol=1e-12)


def test_footprint_half_width_is_045_depth():
    det = mf.Detector(coil_radius_mm=10.0)
    depth = 1000.0
    x = np.linspace(0, 1000, 2001)
    v = det.unit_response(np.c_[x, np.zeros_like(x), np.zeros_like(x)], mf.TargetModel.sphere([0, 0, -depth], 1e-3))
    half = x[np.argmin(np.abs(v - v[0] / 2))]
    assert half / depth == pytest.approx(0.449, abs=0.01)  # closed form: 2 q^4 = 3 + q, q = 1 + s^2
    assert det.footprint_mm(depth) == pytest.approx(0.45 * depth, rel=0.01)


def test_sphere_like_target_is_orientation_invariant():
    rng = np.random.default_rng(2)
    coil = np.c_[rng.uniform(-300, 300, (30, 2)), np.full(30, 50.0)]
    ref = DET.unit_response(coil, mf.TargetModel.shell([0, 0, -100], [1, 0, 0], 1.0, 5e-3, 5e-3, n_dipoles=1))
    for _ in range(5):
        t = mf.TargetModel.shell([0, 0, -100], rng.normal(size=3), 1.0, 5e-3, 5e-3, n_dipoles=1)
        np.testing.assert_allclose(DET.unit_response(coil, t), ref, rtol=1e-12)
    elongated = mf.TargetModel.shell([0, 0, -100], [0, 1, 0], 1.0, 5e-3, 1e-3, n_dipoles=1)
    assert np.abs(DET.unit_response(coil, elongated) - ref).max() > 0.1 * ref.max()


# ------------------------------------------------------------------------------- scenarios
def pivot_detection(dphi_deg: float, theta_deg: float = -15.0) -> dict:
    """Nose visible at the surface, body going down into the soil at one of two headings."""
    nose = np.array([0.0, 0.0, -20.0])
    cands = []
    for phi in (0.0, np.radians(dphi_deg)):
        t = np.radians(theta_deg)
        into = np.array([np.cos(t) * np.cos(phi), np.cos(t) * np.sin(phi), np.sin(t)])
        cands.append({"position_mm": list(nose + 0.5 * SHELL.length_mm * into), "axis": list(-into), "weight": 0.5})
    return {"obj_id": 1, "position_mm": cands[0]["position_mm"], "axis": cands[0]["axis"],
            "covariance": COV.tolist(), "candidates": cands}


def slide_detection(dist_mm: float) -> dict:
    """A buried horizontal shell whose slide along its axis vision could not settle."""
    cands = [{"position_mm": [s, 0.0, -70.0], "axis": [1.0, 0, 0], "weight": 0.5} for s in (-dist_mm / 2, dist_mm / 2)]
    return {"obj_id": 1, "position_mm": [0, 0, -70.0], "axis": [1.0, 0, 0], "covariance": COV.tolist(),
            "candidates": cands}


def run_trials(detection: dict, n: int, seed: int, max_lines: int, clutter_fraction: float = 0.0,
               truth_from_prior: bool = False) -> list[dict]:
    hyps = mf.hypotheses_from_detection(detection, CAT)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        k = i % len(hyps)
        h = hyps[k]
        centre, axis = h.centre_mm, h.axis
        if truth_from_prior:  # the truth deviates from the candidate as vision's covariance says
            d = rng.multivariate_normal(np.zeros(5), h.covariance)
            e = tangent_basis(h.axis)
            centre, axis = centre + d[:3], h.axis + d[3] * e[0] + d[4] * e[1]
        truth = mf.shell_target(h, centre, axis / np.linalg.norm(axis))
        clutter = rng.random() < clutter_fraction
        if clutter:
            pos = [rng.uniform(-300, 300), rng.uniform(-300, 300), rng.uniform(-200, -50)]
            truth = truth + mf.TargetModel.sphere(pos, rng.uniform(1e-4, 1e-3))
        pe = rng.uniform(2.0, 5.0)
        res = mf.scan_loop(hyps, lambda line, j: mf.simulate_readings([line], truth, DET, rng, position_error_mm=pe),
                           DET, max_lines=max_lines)
        r = res.result
        out.append({"truth": str(k), "best": r.best, "decision": r.decision, "p_best": r.posterior[r.best],
                    "p_truth": r.posterior[str(k)], "lines": len(res.lines), "clutter": clutter})
    return out


def rate(trials, pred) -> float:
    return float(np.mean([pred(t) for t in trials]))


def correct(t) -> bool:
    return t["decision"] == "accept" and t["best"] == t["truth"]


def confident_wrong(t) -> bool:
    return t["best"] not in (t["truth"], "other") and t["p_best"] >= 0.95


def two_type_detection(z_mm: float = -60.0) -> dict:
    """A buried horizontal shell whose type the camera could not decide: one candidate per type
    at the same pose (identify's runner-up type candidates, match.type_candidate_min)."""
    cands = [{"position_mm": [0.0, 0.0, z_mm], "axis": [1.0, 0, 0], "weight": w, "obj_id": i}
             for i, w in ((1, 0.6), (2, 0.4))]
    return {"obj_id": 1, "position_mm": [0, 0, z_mm], "axis": [1.0, 0, 0], "covariance": COV.tolist(),
            "candidates": cands}


def test_candidates_carry_their_own_type():
    hyps = mf.hypotheses_from_detection(two_type_detection(), CAT)
    assert [h.obj_id for h in hyps] == [1, 2]
    assert [h.length_mm for h in hyps] == [CAT[1].length_mm, CAT[2].length_mm]
    assert hyps[1].alpha_axial_m3 == CAT[2].alpha_axial_m3 and hyps[1].radius_mm == CAT[2].max_radius_mm
    bad = two_type_detection()
    bad["candidates"][1]["obj_id"] = 7
    with pytest.raises(ev.InvalidInputError, match="not in the catalog"):
        mf.hypotheses_from_detection(bad, CAT)


def test_upright_shell_gets_lines_outside_its_keep_out():
    """A 75 mm shell standing nose up, 57 mm of it out of the soil: its keep-out capsule (175 mm
    around the nose) covered every line of the candidates' own region, and planning raised "no
    scan line fits" (12 of 41 undecided detections of bench/type_settle.py). The lines now reach
    past the zone."""
    det = {"obj_id": 1, "position_mm": [0.0, 0.0, 57.0 - 142.5], "axis": [0.0, 0.0, 1.0], "covariance": COV.tolist(),
           "candidates": [{"position_mm": [0.0, 0.0, 57.0 - 142.5], "axis": [0.0, 0.0, 1.0], "weight": 0.7, "obj_id": 1},
                          {"position_mm": [0.0, 0.0, 57.0 - 167.5], "axis": [0.0, 0.0, 1.0], "weight": 0.3, "obj_id": 2}]}
    hyps = mf.hypotheses_from_detection(det, CAT)
    zones = mf.keep_out(hyps, DET)
    assert zones  # the exposed nose is in the coil's way
    lines = mf.candidate_lines(hyps, DET)
    assert lines
    from excavision.metalfinder.planning import _outside
    for line in lines:
        assert _outside(line[:, :2], zones).all()
    rng = np.random.default_rng(3)
    out = mf.scan_loop(hyps, lambda line, j: mf.simulate_readings([line], mf.shell_target(hyps[0]), DET, rng), DET,
                       max_lines=3)
    assert out.result.decision in ("accept", "escalate", "scan_again") and len(out.lines) >= 1


@pytest.mark.slow
def test_metal_finder_settles_the_type_the_camera_left_open():
    """Same pose, two types (75 / 90 mm: length 285 / 335 mm, polarizability 1.75x, gain known
    only to +-50 %). Measured: 36 of 40 accepted right, 4 escalated, none wrong. Without the
    candidates' own types both hypotheses would predict the same readings (never accepted)."""
    trials = run_trials(two_type_detection(), 60, seed=5, max_lines=3)
    assert rate(trials, correct) >= 0.75, rate(trials, correct)
    assert rate(trials, confident_wrong) <= 0.05


@pytest.mark.slow
@pytest.mark.parametrize("name, detection", [("heading 45 deg", pivot_detection(45.0)),
                                             ("hidden end 10 cm", slide_detection(100.0))])
def test_well_separated_candidates_settled_within_two_lines(name, detection):
    trials = run_trials(detection, 300, seed=11, max_lines=2)
    assert rate(trials, correct) >= 0.99, name
    assert rate(trials, confident_wrong) <= 0.01


@pytest.mark.slow
def test_twenty_degrees_within_three_lines():
    trials = run_trials(pivot_detection(20.0), 300, seed=12, max_lines=3)
    assert rate(trials, correct) >= 0.95
    assert rate(trials, confident_wrong) <= 0.01


@pytest.mark.slow
def test_clutter_never_makes_a_confident_wrong_answer():
    trials = run_trials(pivot_detection(45.0), 300, seed=13, max_lines=2, clutter_fraction=0.4)
    assert sum(t["clutter"] for t in trials) > 90
    assert rate(trials, confident_wrong) <= 0.01
    clean = [t for t in trials if not t["clutter"]]
    assert rate(clean, correct) >= 0.99


@pytest.mark.slow
def test_posterior_is_calibrated_on_hard_cases():
    """Candidates only 3 deg apart (vision's sigma is 1.1 deg), one line: the posterior must mean
    what it says. Truth drawn from the vision prior, as the posterior assumes."""
    trials = run_trials(pivot_detection(3.0), 300, seed=14, max_lines=1, truth_from_prior=True)
    p = np.array([t["p_best"] for t in trials])
    hit = np.array([t["best"] == t["truth"] for t in trials])
    assert 0.6 < hit.mean() < 0.99  # a case that really is hard
    assert abs(p.mean() - hit.mean()) <= 0.05
    hi = p >= 0.9
    assert abs(p[hi].mean() - hit[hi].mean()) <= 0.05


# ------------------------------------------------------------------------------- behaviours
def test_nose_sign_is_settled_although_alpha_is_the_same_for_u_and_minus_u():
    u = np.array([0.3, 0.9, -0.2])
    np.testing.assert_allclose(polarizability(u, 1e-2, 3e-3), polarizability(-u, 1e-2, 3e-3))
    trials = run_trials(pivot_detection(180.0, theta_deg=-10.0), 20, seed=3, max_lines=2)
    assert rate(trials, correct) == 1.0


def test_identical_candidates_are_indistinguishable():
    d = pivot_detection(0.0)
    hyps = mf.hypotheses_from_detection(d, CAT)
    rng = np.random.default_rng(4)
    truth = mf.shell_target(hyps[0])
    line = mf.next_line(hyps, None, DET)
    r = mf.fuse(hyps, mf.simulate_readings([line], truth, DET, rng), DET, lines_left=2)
    assert "indistinguishable" in r.flags
    assert r.decision == "escalate"
    assert abs(r.posterior["0"] - r.posterior["1"]) < 0.2


def test_neighbouring_shell_gives_misfit_or_other():
    d = pivot_detection(45.0)
    hyps = mf.hypotheses_from_detection(d, CAT)
    rng = np.random.default_rng(5)
    bad = 0
    for i in range(10):
        truth = mf.shell_target(hyps[i % 2]) + mf.TargetModel.shell([150, -200, -80], [0.2, 1, 0], 285.0, 1.2e-2, 3e-3)
        out = mf.scan_loop(hyps, lambda line, j: mf.simulate_readings([line], truth, DET, rng), DET, max_lines=2)
        r = out.result
        bad += ("misfit" in r.flags) or r.best == "other"
        assert not (r.decision == "accept" and r.best != str(i % 2))
    assert bad >= 8


def test_planned_lines_beat_random_lines_of_the_same_length():
    d = pivot_detection(8.0)
    hyps = mf.hypotheses_from_detection(d, CAT)
    rng = np.random.default_rng(6)
    planned = mf.next_line(hyps, None, DET)
    length = np.linalg.norm(planned[-1] - planned[0])
    gains = []
    for i in range(60):
        k = i % 2
        truth = mf.shell_target(hyps[k])
        a, c = rng.uniform(0, np.pi), rng.uniform(-200, 200, 2)
        s = np.linspace(-length / 2, length / 2, len(planned))
        rand = np.c_[c[0] + s * np.cos(a), c[1] + s * np.sin(a), np.full(len(s), DET.height_mm)]
        p_plan = mf.fuse(hyps, mf.simulate_readings([planned], truth, DET, rng), DET).posterior[str(k)]
        p_rand = mf.fuse(hyps, mf.simulate_readings([rand], truth, DET, rng), DET).posterior[str(k)]
        gains.append(np.log(max(p_plan, 1e-12)) - np.log(max(p_rand, 1e-12)))
    g = np.array(gains)
    # Log-posterior of the truth is higher after the planned line, significantly (t > 2.5).
    assert g.mean() > 0 and g.mean() / (g.std(ddof=1) / np.sqrt(len(g))) > 2.5


def test_band_width_grows_with_covariance_and_plan_contract():
    d = pivot_detection(30.0)
    widths = []
    for scale in (1.0, 4.0, 16.0):
        d["covariance"] = (COV * scale).tolist()
        widths.append(mf.band_width_mm(mf.hypotheses_from_detection(d, CAT), DET))
    assert widths[0] < widths[1] < widths[2]
    # 2 (k sigma_perp + footprint), with sigma_perp from the hidden end's lateral uncertainty.
    for h in mf.hypotheses_from_detection(d, CAT):
        e1 = tangent_basis(h.axis)[0]
        s_perp = np.sqrt(e1 @ h.covariance[:3, :3] @ e1 + (0.5 * h.length_mm) ** 2 * h.covariance[3, 3])
        expected = 2 * (2 * s_perp + DET.footprint_mm(DET.height_mm + max(0.0, -h.centre_mm[2])))
        assert expected <= widths[2] + 1e-9
    p = mf.plan(mf.hypotheses_from_detection(d, CAT), DET, n_lines=2)
    assert set(p) >= {"lines", "band_width_mm", "keep_out"}
    assert len(p["lines"]) == 2 and all(len(pt) == 3 for pt in p["lines"][0])
    assert all(pt[2] == pytest.approx(DET.height_mm) for pt in p["lines"][0])


def test_keep_out_around_the_exposed_part():
    det = {"obj_id": 2, "position_mm": [0, 0, 10.0], "axis": [1.0, 0, 0], "covariance": COV.tolist(),
           "candidates": [{"position_mm": [0, 0, 10.0], "axis": [1.0, 0, 0], "weight": 1.0}]}
    hyps = mf.hypotheses_from_detection(det, CAT)
    zones = mf.keep_out(hyps, DET)
    assert len(zones) == 1 and zones[0]["radius_mm"] > CAT[2].max_radius_mm + DET.coil_radius_mm
    for line in mf.candidate_lines(hyps, DET):
        assert np.all(np.abs(line[:, 1]) > zones[0]["radius_mm"] - 1e-6) or np.all(
            np.abs(line[:, 0]) > 0.5 * CAT[2].length_mm)


# ------------------------------------------------------------------------------- bad input
def test_bad_readings():
    good = np.c_[np.linspace(-200, 200, 41), np.zeros(41), np.full(41, 50.0), np.ones(41)]
    mf.Readings.from_array(good)
    nan = good.copy()
    nan[5, 3] = np.nan
    with pytest.raises(ev.InvalidInputError, match="NaN"):
        mf.Readings.from_array(nan)
    with pytest.raises(ev.InvalidInputError, match="empty"):
        mf.Readings.from_array(np.zeros((0, 4)))
    with pytest.raises(ev.InvalidInputError, match="acquisition order"):
        rng = np.random.default_rng(0)
        mf.Readings.from_array(good[rng.permutation(41)], line=np.zeros(41, int))
    with pytest.raises(ev.InvalidInputError, match="millimetres"):
        mf.Readings.from_array(good * np.array([1e-3, 1e-3, 1e-3, 1]))
    with pytest.raises(ev.InvalidInputError, match=r"\(N, 4\)"):
        mf.Readings.from_array(good[:, :3])


def test_readings_far_from_every_candidate_escalate():
    hyps = mf.hypotheses_from_detection(pivot_detection(45.0), CAT)
    far = np.c_[np.linspace(3000, 3400, 41), np.zeros(41), np.full(41, 50.0), np.ones(41)]
    r = mf.fuse(hyps, mf.Readings.from_array(far), DET)
    assert r.decision == "escalate" and "far" in r.flags and r.reasons


def test_readings_csv_round_trip(tmp_path):
    rng = np.random.default_rng(8)
    hyps = mf.hypotheses_from_detection(pivot_detection(45.0), CAT)
    lines = [mf.next_line(hyps, None, DET)]
    lines.append(mf.next_line(hyps, None, DET, lines))
    r = mf.simulate_readings(lines, mf.shell_target(hyps[0]), DET, rng)
    mf.write_readings_csv(tmp_path / "r.csv", r)
    back = mf.read_readings_csv(tmp_path / "r.csv")
    np.testing.assert_allclose(back.coil_mm, r.coil_mm, atol=1e-3)
    np.testing.assert_array_equal(back.value, r.value)
    np.testing.assert_array_equal(back.line, r.line)
    (tmp_path / "bad.csv").write_text("x,y,z,v\n1,2,3,4\n")
    with pytest.raises(ev.FileFormatError, match="bad.csv"):
        mf.read_readings_csv(tmp_path / "bad.csv")


def test_cli_plan_and_fuse(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    d = pivot_detection(45.0)
    det = dict(d, id="1/0/0", name="shell-75", score=0.9, R=[1, 0, 0, 0, 1, 0, 0, 0, 1], t=[0, 0, 700],
               theta_deg=-15.0, phi_deg=0.0, observable={"axial": True, "nose_sign": True})
    report = {"images": [{"scene_id": 1, "im_id": 0, "stage_ms": {}, "detections": [det]}]}
    ev.io.write_report(tmp_path / "report.json", report)
    exe = str(Path(sys.executable).with_name("excavision"))
    r = subprocess.run([exe, "metalfinder", "plan", str(tmp_path / "report.json"), "--detection", "1/0/0",
                        "--out", str(tmp_path / "plan.json")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert len(plan["lines"]) == 2 and plan["band_width_mm"] > 0
    hyps = mf.hypotheses_from_detection(d, CAT)
    rng = np.random.default_rng(9)
    readings = mf.simulate_readings([np.array(plan["lines"][0])], mf.shell_target(hyps[1]), DET, rng)
    mf.write_readings_csv(tmp_path / "r.csv", readings)
    r = subprocess.run([exe, "metalfinder", "fuse", str(tmp_path / "report.json"), str(tmp_path / "r.csv"),
                        "--detection", "1/0/0", "--out", str(tmp_path / "fused.json")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    fused = json.loads((tmp_path / "fused.json").read_text())
    assert fused["best"] == "1" and fused["decision"] == "accept"
    assert set(fused["posterior"]) == {"0", "1", "other"}
    assert set(fused["pose"]) == {"hypothesis", "position_mm", "axis", "obj_id"} and fused["audit"]
    assert fused["pose"]["obj_id"] == 1  # candidates without obj_id are the detection's type
    assert fused["pose"]["hypothesis"] == fused["best"]
    assert (fused["pose"]["axis"] is None) == (fused["best"] == "other")
    r = subprocess.run([exe, "metalfinder", "fuse", str(tmp_path / "report.json"), str(tmp_path / "r.csv"),
                        "--detection", "9/9/9"], capture_output=True, text=True)
    assert r.returncode != 0 and "9/9/9" in r.stderr + r.stdout


@pytest.mark.parametrize("name, theta_deg", [("shell-75", 0.0), ("shell-90", 30.0)])
def test_fused_pose_agrees_with_the_simulators_metal(name, theta_deg):
    """The simulator's metal (sim.geometry.dipoles: slices weighted by their steel volume) against
    the finder's model of a hypothesis (volume_weights of the catalog profile). With the vision
    pose exact and a loose prior (10 mm), the fused centre stays within 6 mm of the truth
    (measured 1.9 / 2.6 mm median). Dipoles split evenly put the weight centre 10-20 mm
    nose-wards, and the fit moved a lying 75 mm shell 30 mm off (bench/type_settle.py had fused
    poses 10-25 mm off where vision was within 5 mm)."""
    import math

    from excavision.sim import Scene, SoilSpec

    scene = Scene(soil=SoilSpec(), seed=3)
    scene.add_object(name, 0.0, 0.0, phi=0.3, theta=math.radians(theta_deg), exposed_ratio=0.3)
    r = scene.render_depth()
    g = scene.ground_truth(r)[0]
    info = g["info"]
    det = {"obj_id": g["obj_id"], "position_mm": list(info["position_mm"]), "axis": list(info["axis"]),
           "covariance": np.diag([100.0, 100.0, 100.0, 4e-4, 4e-4]).tolist(),
           "candidates": [{"position_mm": list(info["position_mm"]), "axis": list(info["axis"]), "weight": 1.0}]}
    metal = mf.target_from_truth([info], [g["obj_id"]], CAT)
    hyps = mf.hypotheses_from_detection(det, CAT)
    w = mf.volume_weights(CAT[g["obj_id"]].profile, 7)
    assert w.sum() == pytest.approx(1.0) and w[0] > w[-1]  # the cylinder carries more than the nose
    rng = np.random.default_rng(4)
    errs = []
    for _ in range(6):
        lines = [np.asarray(x) for x in mf.plan(hyps, DET, n_lines=2)["lines"]]
        fused = mf.fuse(hyps, mf.simulate_readings(lines, metal, DET, rng, position_error_mm=2.0), DET, lines_left=0)
        errs.append(np.linalg.norm(np.asarray(fused.pose["position_mm"]) - info["position_mm"]))
    assert max(errs) <= 6.0, errs
    with pytest.raises(ev.InvalidInputError):
        mf.volume_weights([[0.0, 1.0]], 7)
    with pytest.raises(ev.InvalidInputError):
        mf.TargetModel.shell([0, 0, 0], [1, 0, 0], 100.0, 1e-3, 1e-3, 7, weights=np.ones(3))
