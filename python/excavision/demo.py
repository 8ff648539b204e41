"""`excavision demo`: the whole job on a simulated pit, end to end.

simulate (paper rig, a 75 mm shell inclined 30 deg, 40 % exposed, and a 90 mm neighbour lying
on the surface) -> range noise -> segment -> identify -> metal-finder plan for the buried shell ->
simulated readings from the scene's truth -> fuse, scan again if needed -> decision; figures of
every step in OUT.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from . import metalfinder as mf
from .catalog import Catalog
from .errors import InvalidInputError

__all__ = ["run_demo"]


def _scene(seed: int):
    from .sim import Scene, SoilSpec

    scene = Scene(soil=SoilSpec(), seed=seed)
    k = scene.add_object("shell-75", -40.0, 10.0, phi=math.radians(15), theta=math.radians(30), exposed_ratio=0.4)
    scene.add_object("shell-90", 40.0, -150.0, phi=math.radians(-10), theta=0.0, exposed_ratio=1.0)
    return scene, k


def run_demo(out: str | Path, seed: int = 0, force: bool = False, log=print) -> dict:
    from .identify import detection_to_json, identify
    from .sim import apply_range_noise

    out = Path(out)
    if out.exists() and any(out.iterdir()) and not force:
        raise FileExistsError(f"{out}: exists and is not empty; pass --force to replace its files")
    out.mkdir(parents=True, exist_ok=True)
    catalog = Catalog.builtin()
    rng = np.random.default_rng(seed)
    scene, k = _scene(seed)
    render = scene.render_depth()
    truth = scene.ground_truth(render)
    depth = apply_range_noise(render.depth_mm, float(scene.camera.K[0, 0]), rng)
    result = identify(depth, scene.camera, catalog)
    log(f"identify: {len(result.detections)} detection(s) in {result.stage_ms.get('total', 0):.0f} ms")
    dets = [detection_to_json(d, f"0/0/{n}", scene.camera) for n, d in enumerate(result.detections)]
    for d in dets:
        log(f"  {d['id']}: {d['name']} at ({', '.join(f'{x:.0f}' for x in d['position_mm'])}) mm, "
            f"theta {d['theta_deg']:.1f} deg, phi {d['phi_deg']:.1f} deg, axial observable {d['observable']['axial']}, "
            f"nose observable {d['observable']['nose_sign']}, {len(d['candidates'])} candidate(s)")
    if not dets:
        raise InvalidInputError("demo: nothing was identified")
    # The metal finder settles the detection nearest the buried shell's truth.
    t_pos = np.asarray(truth[k]["info"]["position_mm"])
    target_det = min(dets, key=lambda d: np.linalg.norm(np.asarray(d["position_mm"]) - t_pos))
    hyps = mf.hypotheses_from_detection(target_det, catalog)
    detector = mf.Detector()
    others = [d for d in dets if d is not target_det]
    known_bodies = [h for d in others for h in mf.hypotheses_from_detection(d, catalog)]
    plan = mf.plan(hyps, detector, n_lines=2, known=known_bodies)
    metal = mf.target_from_truth([t["info"] for t in truth], [t["obj_id"] for t in truth], catalog)
    # The other detections are known metal: part of every hypothesis' prediction.
    known = None
    for d in others:
        m = catalog[d["obj_id"]]
        n = mf.dipole_count(m.length_mm)
        t = mf.TargetModel.shell(d["position_mm"], d["axis"], m.length_mm, m.alpha_axial_m3, m.alpha_transverse_m3,
                                 n, weights=mf.volume_weights(m.profile, n))
        known = t if known is None else known + t
    outcome = mf.scan_loop(hyps, lambda line, j: mf.simulate_readings([line], metal, detector, rng), detector,
                           max_lines=3, known=known, known_bodies=known_bodies)
    fused = outcome.result.to_json()
    log(f"metal finder: {len(outcome.lines)} line(s), decision {fused['decision']}, best {fused['best']} "
        f"(p = {fused['posterior'][fused['best']]:.3f}), flags {fused['flags']}")
    summary = {"detections": dets, "metalfinder_detection": target_det["id"], "plan": plan, "fused": fused,
               "truth": [{"obj_id": t["obj_id"], "position_mm": list(map(float, t["info"]["position_mm"])),
                          "axis": list(map(float, t["info"]["axis"]))} for t in truth]}
    (out / "demo.json").write_text(json.dumps(summary, indent=1, default=float) + "\n")
    _figures(out, depth, result.labels, dets, summary["truth"], plan, outcome, scene.camera)
    log(f"figures and demo.json in {out}")
    return summary


def _figures(out: Path, depth, labels, dets, truth, plan, outcome, camera) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    im = ax[0].imshow(depth, cmap="viridis")
    fig.colorbar(im, ax=ax[0], label="depth (mm)")
    ax[0].set_title("range image (simulated, with noise)")
    ax[1].imshow(np.ma.masked_equal(labels, 0), cmap="tab20", interpolation="nearest")
    for d in dets:
        c = np.asarray(d["position_mm"])
        a = np.asarray(d["axis"])
        for p0, p1 in [(c - a * 140, c + a * 140)]:
            uv = [camera.project(camera.world_to_camera(p)) for p in (p0, p1)]
            ax[1].plot([uv[0][0], uv[1][0]], [uv[0][1], uv[1][1]], "r-", lw=2)
        u, v = camera.project(camera.world_to_camera(c))
        ax[1].text(u, v, f"{d['name']}\n{'axial ok' if d['observable']['axial'] else 'axial ?'}", color="w",
                   fontsize=8)
    ax[1].set_title("segments and identified axes")
    fig.tight_layout()
    fig.savefig(out / "identify.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 6))
    for t in truth:
        c, a = np.asarray(t["position_mm"]), np.asarray(t["axis"])
        ax.plot(*np.c_[c - a * 140, c + a * 140][:2], "k-", lw=6, alpha=0.3)
    for z in plan["keep_out"]:
        a, b, rad = np.asarray(z["from_mm"]), np.asarray(z["to_mm"]), z["radius_mm"]
        d = b - a
        ang = math.atan2(d[1], d[0]) if np.linalg.norm(d) > 0 else 0.0
        t1 = np.linspace(ang + np.pi / 2, ang + 3 * np.pi / 2, 30)
        t2 = t1 + np.pi
        outline = np.vstack([a + rad * np.c_[np.cos(t1), np.sin(t1)], b + rad * np.c_[np.cos(t2), np.sin(t2)]])
        ax.fill(outline[:, 0], outline[:, 1], color="r", alpha=0.12, label="keep-out (coil centre)")
    for i, line in enumerate(outcome.lines):
        ax.plot(line[:, 0], line[:, 1], "-", lw=1.5, label=f"scan line {i + 1}")
    r = outcome.readings
    sc = ax.scatter(r.coil_mm[:, 0], r.coil_mm[:, 1], c=r.value, s=12, cmap="magma")
    fig.colorbar(sc, ax=ax, label="reading")
    for h in plan["hypotheses"]:
        ax.plot(*np.asarray(h["position_mm"])[:2], "o", ms=6)
        ax.annotate(h["label"], np.asarray(h["position_mm"])[:2])
    fused = outcome.result
    ax.set_title(f"metal finder: {fused.decision}, best {fused.best} (p = {fused.posterior[fused.best]:.2f})")
    ax.set_aspect("equal")
    ax.set_xlabel("world x (mm)")
    ax.set_ylabel("world y (mm)")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "metalfinder.png", dpi=110)
    plt.close(fig)
