"""Bit-for-bit record of `ev.identify`'s output, to check that a speed change leaves every number
as it was. Scenes: paper conditions 1..9 for both shells, seeds 0 and 1, and random scenes
0..49; each on exact depth and with the stereo-like range noise (`apply_range_noise`), each
identified with its true labels (match.min_protrusion_mm = 5, as bench/_calib.py) and with the
default segmentation. Recorded per call: every field of every detection (candidates and
covariance included) as exact float hex, the notes, and SHA-256 digests of `labels` and
`object_labels`. Asserts nothing; `--check` prints the calls that differ.

    .venv/bin/python bench/identify_equality.py --write /tmp/before.json [--cache DIR]
    .venv/bin/python bench/identify_equality.py --check /tmp/before.json [--cache DIR] [--save /tmp/after.json]
        [--set match.gls_max_px=4000 ...]

`--set SECTION.FIELD=VALUE` (repeatable) changes a config field in both calls (an option's effect).
`--cache DIR` keeps the rendered inputs (npz) between runs, so that only `identify` is rerun.
`--check` also prints how far the outputs moved when they are not bit-identical (a change
that alters numbers on purpose, e.g. another solver): calls whose detection count or types
changed, and the largest moves over the detections paired in order (position mm, axis deg,
covariance entries relative to sqrt(C_ii C_jj), type confidence, axial interval mm, flags).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

import excavision as ev
from _config_set import apply_sets

F_PX = 513.5  # the paper rig's focal length (the simulator's range noise model)


def scenes():
    for cond in sorted(ev.sim.PAPER_CONDITIONS):
        for model in ("shell-75", "shell-90"):
            for seed in (0, 1):
                yield f"paper{cond}-{model}-s{seed}", lambda c=cond, m=model, s=seed: ev.sim.paper_scene(c, m, seed=s), seed
    for seed in range(50):
        yield f"random-s{seed}", lambda s=seed: ev.sim.random_scene(s), seed


def inputs(name, make, seed, cache: Path | None):
    f = cache / f"{name}.npz" if cache else None
    if f is not None and f.exists():
        z = np.load(f, allow_pickle=True)
        return z["camera"].item(), z["exact"], z["noisy"], z["labels"]
    try:
        scene = make()
    except ev.InvalidInputError:
        return None
    r = scene.render_depth()
    noisy = ev.sim.apply_range_noise(r.depth_mm, F_PX, np.random.default_rng(seed))
    out = (scene.camera, np.asarray(r.depth_mm, dtype=np.float32), np.asarray(noisy, dtype=np.float32),
           np.asarray(r.labels, dtype=np.int32))
    if f is not None:
        f.parent.mkdir(parents=True, exist_ok=True)
        np.savez(f, camera=np.array(out[0], dtype=object), exact=out[1], noisy=out[2], labels=out[3])
    return out


def hexes(a) -> list[str]:
    return [float(x).hex() for x in np.asarray(a, dtype=np.float64).ravel()]


def digest(a) -> str:
    if a is None:
        return "none"
    a = np.ascontiguousarray(a)
    return f"{a.dtype}{a.shape}:" + hashlib.sha256(a.tobytes()).hexdigest()


def record(res) -> dict:
    dets = []
    for d in res.detections:
        dets.append({
            "obj_id": d.obj_id, "name": d.name, "score": hexes([d.score]),
            "R": hexes(d.pose_m2c.R), "t": hexes(d.pose_m2c.t), "position": hexes(d.position_mm),
            "axis": hexes(d.axis), "cov": hexes(d.covariance),
            "observable": [bool(d.observable.axial), bool(d.observable.nose_sign)],
            "axial": hexes([d.axial_min_mm, d.axial_max_mm]), "conf": hexes([d.type_confidence]),
            "runner_up": [d.runner_up_obj_id, *hexes([d.runner_up_confidence])],
            "segment_label": d.segment_label, "pixels": d.pixels, "rms": hexes([d.rms_mm]),
            "candidates": [[c.obj_id, *hexes(c.position_mm), *hexes(c.axis), *hexes([c.weight])] for c in d.candidates],
        })
    return {"detections": dets, "notes": list(res.notes), "labels": digest(res.labels),
            "object_labels": digest(res.object_labels)}


def floats(h: list[str]) -> np.ndarray:
    return np.array([float.fromhex(x) for x in h])


def moves(ref: dict, out: dict) -> dict:
    """How far the detections moved between two records (see the module docstring)."""
    m = {"calls": 0, "count_changed": [], "type_changed": [], "notes_changed": 0, "flags_changed": [],
         "pos_mm": (0.0, ""), "axis_deg": (0.0, ""), "cov_rel": (0.0, ""), "conf": (0.0, ""), "axial_mm": (0.0, ""),
         "n_paired": 0}

    def worst(key, value, where):
        if value > m[key][0]:
            m[key] = (value, where)

    for k in sorted(set(ref) | set(out)):
        a, b = ref.get(k), out.get(k)
        m["calls"] += 1
        if a is None or b is None:
            m["count_changed"].append(k)
            continue
        m["notes_changed"] += a["notes"] != b["notes"]
        da, db = a["detections"], b["detections"]
        if len(da) != len(db):
            m["count_changed"].append(f"{k} ({len(da)} -> {len(db)})")
        for i, (x, y) in enumerate(zip(da, db)):
            where = f"{k}#{i}"
            m["n_paired"] += 1
            if (x["obj_id"], x["runner_up"][0]) != (y["obj_id"], y["runner_up"][0]):
                m["type_changed"].append(f"{where} ({x['obj_id']} -> {y['obj_id']})")
                continue
            if x["observable"] != y["observable"]:
                m["flags_changed"].append(f"{where} ({x['observable']} -> {y['observable']})")
            worst("pos_mm", float(np.abs(floats(x["position"]) - floats(y["position"])).max()), where)
            ax, ay = floats(x["axis"]), floats(y["axis"])
            c = abs(float(ax @ ay)) / (np.linalg.norm(ax) * np.linalg.norm(ay))
            worst("axis_deg", float(np.degrees(np.arccos(min(1.0, c)))), where)
            ca, cb = floats(x["cov"]), floats(y["cov"])
            n = int(round(np.sqrt(ca.size)))
            ca, cb = ca.reshape(n, n), cb.reshape(n, n)
            s = np.sqrt(np.outer(np.diag(ca), np.diag(ca)))
            worst("cov_rel", float((np.abs(ca - cb) / np.where(s > 0, s, 1.0)).max()), where)
            worst("conf", abs(floats(x["conf"])[0] - floats(y["conf"])[0]), where)
            axa, axb = floats(x["axial"]), floats(y["axial"])
            fin = np.isfinite(axa) & np.isfinite(axb)
            if np.any(np.isfinite(axa) != np.isfinite(axb)):
                m["flags_changed"].append(f"{where} (axial interval finiteness)")
            if fin.any():
                worst("axial_mm", float(np.abs(axa[fin] - axb[fin]).max()), where)
    return m


def print_moves(m: dict) -> None:
    print(f"moves over {m['n_paired']} paired detections of {m['calls']} calls:")
    print(f"  detection count changed in {len(m['count_changed'])} calls: {m['count_changed'][:10]}")
    print(f"  type (or runner-up) changed: {len(m['type_changed'])}: {m['type_changed'][:10]}")
    print(f"  observable flags / interval finiteness changed: {len(m['flags_changed'])}: {m['flags_changed'][:10]}")
    print(f"  notes changed in {m['notes_changed']} calls")
    for key, unit in (("pos_mm", "mm"), ("axis_deg", "deg"), ("cov_rel", "of sqrt(Cii Cjj)"), ("conf", ""),
                      ("axial_mm", "mm")):
        v, where = m[key]
        print(f"  max {key:8s} {v:.3g} {unit} ({where})")


def run(cache: Path | None, sets: list[str] = ()) -> dict:
    out = {}
    for name, make, seed in scenes():
        got = inputs(name, make, seed, cache)
        if got is None:
            continue
        camera, exact, noisy, labels = got
        for noise_name, depth in (("exact", exact), ("noisy", noisy)):
            true_cfg = apply_sets(ev.Config(), sets)
            true_cfg.match.min_protrusion_mm = 5.0
            out[f"{name}/{noise_name}/true"] = record(ev.identify(depth, camera, config=true_cfg, labels=labels))
            out[f"{name}/{noise_name}/own"] = record(ev.identify(depth, camera, config=apply_sets(ev.Config(), sets)))
        print(f"{name}", file=sys.stderr, flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write")
    g.add_argument("--check")
    ap.add_argument("--cache")
    ap.add_argument("--save", help="with --check: also write this run's record here")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    args = ap.parse_args()
    out = run(Path(args.cache) if args.cache else None, args.set)
    n_det = sum(len(v["detections"]) for v in out.values())
    if args.write:
        Path(args.write).write_text(json.dumps(out, indent=0, sort_keys=True))
        print(f"wrote {len(out)} calls, {n_det} detections to {args.write}")
        return
    ref = json.loads(Path(args.check).read_text())
    if args.save:
        Path(args.save).write_text(json.dumps(out, indent=0, sort_keys=True))
    bad = [k for k in sorted(set(ref) | set(out)) if ref.get(k) != out.get(k)]
    for k in bad[:20]:
        a, b = ref.get(k), out.get(k)
        parts = [f for f in ("detections", "notes", "labels", "object_labels") if (a or {}).get(f) != (b or {}).get(f)]
        print(f"DIFFERS {k}: {', '.join(parts)}")
    print(f"{len(out)} calls, {n_det} detections: {len(bad)} differ from {args.check}"
          + (" (bit-identical)" if not bad else ""))
    if bad:
        print_moves(moves(ref, out))
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
