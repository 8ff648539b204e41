"""Analytic trinocular renders for the stereo tests: a textured soil plane and a partly buried
textured cylinder (a shell body), ray-cast exactly into the three cameras of the paper's rig, with
band-limited (sum-of-sinusoids) texture so that sub-pixel shifts are exact, 2 x 2 supersampled.
The real simulator (issue 3) comes later; this is an independent ground truth."""
from __future__ import annotations

import numpy as np

import excavision as ev


def paper_trinocular(baseline_mm: float = 100.0, vertical_mm: float | None = None) -> list[ev.Camera]:
    """Reference camera of the paper rig plus +x (horizontal) and +y (vertical) image offsets."""
    cam = ev.Camera.paper_rig()
    bv = baseline_mm if vertical_mm is None else vertical_mm
    return [cam] + [ev.Camera(cam.K, cam.width, cam.height, cam.R_w2c, cam.t_w2c - np.asarray(o))
                    for o in ([baseline_mm, 0.0, 0.0], [0.0, bv, 0.0])]


class Texture:
    """Sum of random sinusoids, wavelengths in [lo, hi] mm: smooth, so exact to resample."""

    def __init__(self, seed: int, n: int = 24, lo: float = 3.0, hi: float = 25.0, contrast: float = 1.0):
        rng = np.random.default_rng(seed)
        lam = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        ang = rng.uniform(0, np.pi, n)
        self.k = (2 * np.pi / lam)[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
        self.phase = rng.uniform(0, 2 * np.pi, n)
        self.amp = contrast * 110.0 / np.sqrt(n / 2.0)

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        out = np.zeros(a.shape)
        for (ka, kb), ph in zip(self.k, self.phase):
            out += np.sin(ka * a + kb * b + ph)
        return 128.0 + self.amp * out


def render(cameras: list[ev.Camera], radius: float = 37.5, axis_z: float = 10.0, length: float = 280.0,
           cylinder_contrast: float = 1.0, shading: float = 0.0, ss: int = 2, seed: int = 1):
    """Images (uint8, one per camera) and the reference camera's z-depth (mm) and object id
    (0 soil, 1 cylinder) at the pixel centres. The cylinder axis runs along world x (the image x
    axis), so its long silhouettes are parallel to the horizontal baseline."""
    soil, shell, cap = Texture(seed), Texture(seed + 1, contrast=cylinder_contrast), Texture(seed + 2)
    images, depth, label = [], None, None
    for ci, cam in enumerate(cameras):
        w, h = cam.width, cam.height
        offs = (np.arange(ss) + 0.5) / ss - 0.5 if ss > 1 else np.zeros(1)
        acc = np.zeros((h, w))
        samples = [(0.0, 0.0)] if ci == 0 else []
        samples += [(ox, oy) for oy in offs for ox in offs]
        for si, (ox, oy) in enumerate(samples):
            u, v = np.meshgrid(np.arange(w) + ox, np.arange(h) + oy)
            ray_c = np.stack([(u - cam.K[0, 2]) / cam.K[0, 0], (v - cam.K[1, 2]) / cam.K[1, 1], np.ones_like(u)], -1)
            d = ray_c @ cam.R_w2c  # world direction: R^T r, row-vector form
            c = cam.center_world
            t_best = np.full((h, w), np.inf)
            val = np.zeros((h, w))
            obj = np.zeros((h, w), np.int32)
            # soil plane z = 0 (texture evaluated last, only where the soil is the first hit)
            t = -c[2] / d[..., 2]
            p = c + t[..., None] * d
            ok = t > 0
            t_best[ok] = t[ok]
            val[ok] = soil(p[..., 0][ok], p[..., 1][ok])
            # cylinder side: y^2 + (z - zc)^2 = R^2, |x| <= L/2, above the soil
            a = d[..., 1] ** 2 + d[..., 2] ** 2
            b = 2 * (c[1] * d[..., 1] + (c[2] - axis_z) * d[..., 2])
            cc = c[1] ** 2 + (c[2] - axis_z) ** 2 - radius ** 2
            disc = b * b - 4 * a * cc
            with np.errstate(invalid="ignore"):
                t = (-b - np.sqrt(disc)) / (2 * a)
            p = c + t[..., None] * d
            ok = (disc > 0) & (t > 0) & (np.abs(p[..., 0]) <= length / 2) & (p[..., 2] >= 0) & (t < t_best)
            ang = np.arctan2(p[..., 2] - axis_z, p[..., 1])
            lum = 1.0 + shading * (np.sin(ang) - 0.5)
            t_best[ok] = t[ok]
            val[ok] = (shell(p[..., 0][ok], radius * ang[ok]) - 128.0) * lum[ok] + 128.0 * lum[ok]
            obj[ok] = 1
            # end caps x = +-L/2
            for xc in (-length / 2, length / 2):
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = (xc - c[0]) / d[..., 0]
                p = c + t[..., None] * d
                inside = p[..., 1] ** 2 + (p[..., 2] - axis_z) ** 2 <= radius ** 2
                ok = (t > 0) & inside & (p[..., 2] >= 0) & (t < t_best)
                t_best[ok] = t[ok]
                val[ok] = cap(p[..., 1][ok], p[..., 2][ok])
                obj[ok] = 1
            if ci == 0 and si == 0:
                depth = t_best * ray_c[..., 2] / np.linalg.norm(ray_c, axis=-1) * np.linalg.norm(ray_c, axis=-1)
                label = obj
                continue
            acc += val
        images.append(np.clip(np.rint(acc / (len(samples) - (1 if ci == 0 else 0))), 0, 255).astype(np.uint8))
    return images, depth.astype(np.float32), label


# ------------------------------------------------------------------ simulator scenes (issue 3)
def sim_paper_scenes(count: int = 1, seed: int = 0) -> list[dict]:
    """The simulator's paper preset (9 conditions x 2 types x count): the three rig images and the
    reference camera's exact z-depth and object labels (0 soil, k > 0 object)."""
    from excavision.sim.dataset import preset_scenes

    out = []
    for sid, im, sc in preset_scenes("paper", count, seed):
        r = sc.render_depth()
        out.append({"sid": sid, "im": im, "images": sc.render_stereo(), "rig": sc.rig(),
                    "depth": r.depth_mm, "labels": r.labels})
    return out


def add_scene_arguments(ap) -> None:
    """The bench scripts' common arguments: which paper scenes, their npz cache, StereoConfig overrides."""
    from pathlib import Path

    ap.add_argument("--count", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", type=Path, default=None, help="npz of the rendered scenes (written when missing)")
    ap.add_argument("overrides", nargs="*", help="StereoConfig key=value")


def scenes_from_arguments(a) -> tuple[list[dict], dict]:
    """sim_paper_scenes(a.count, a.seed), read from / written to the npz a.cache when given, and the
    key=value overrides as a dict."""
    over = dict(kv.split("=", 1) for kv in a.overrides)
    if a.cache is not None and a.cache.exists():
        return list(np.load(a.cache, allow_pickle=True)["scenes"]), over
    scenes = sim_paper_scenes(a.count, a.seed)
    if a.cache is not None:
        np.savez(a.cache, scenes=np.array(scenes, dtype=object))
    return scenes, over


def silhouette_band(labels: np.ndarray, depth: np.ndarray, f: float, margin_px: int, mm: float = 5.0) -> np.ndarray:
    """Pixels within `mm` (at their true depth) of a label boundary, on either side (soil or
    object), outside a `margin_px` image border."""
    from scipy import ndimage

    edge = np.zeros(labels.shape, bool)
    dv = labels[1:] != labels[:-1]
    dh = labels[:, 1:] != labels[:, :-1]
    edge[1:] |= dv
    edge[:-1] |= dv
    edge[:, 1:] |= dh
    edge[:, :-1] |= dh
    band = (ndimage.distance_transform_edt(~edge) * depth / f <= mm) & np.isfinite(depth)
    band[:margin_px] = band[-margin_px:] = False
    band[:, :margin_px] = band[:, -margin_px:] = False
    return band


def occluded(disparity: np.ndarray, vertical: bool = False) -> np.ndarray:
    """Reference pixels the pair's target camera cannot see, from the reference's true disparity
    (the target sees pixel u at u - d along the baseline, x or y): p is hidden when a pixel t > 0
    further along has d(p + t) >= d(p) + t (it lands on the same target pixel or beyond, nearer)."""
    d = np.where(np.isfinite(disparity), disparity, -np.inf)
    if vertical:
        d = d.T
    out = np.zeros(d.shape, bool)
    for t in range(1, int(np.ceil(np.max(d[np.isfinite(d)], initial=0.0))) + 2):
        if t >= d.shape[1]:
            break
        out[:, :-t] |= d[:, t:] >= d[:, :-t] + t
    out &= np.isfinite(d)
    return out.T if vertical else out


def sim_accuracy(scenes: list[dict], config: ev.Config | None = None, baseline_mm: float = 100.0,
                 classes: bool = False) -> dict:
    """Issue 7's simulator acceptance figures, pooled over `scenes`, against the exact render:
    - on the shells (label > 0): `cover` (valid fraction), `median_mm` = median |z - z_true| over the
      valid shell pixels, `bad1` = fraction of the valid shell pixels whose disparity is off by > 1 px;
    - silhouettes: the pixels of silhouette_band (5 mm) inside the part of the image both pairs see
      over the whole disparity range; a pixel is bad when it is MISSING (no depth) or WRONG (off by
      > 1 px), both counted (`tri_missing`, `tri_wrong`, and `hor_*` for the horizontal pair alone
      with the same settings); `sil_ratio` = bad(trinocular) / bad(horizontal pair);
    - `bias_mm`: median signed z - z_true on the valid shell pixels (> 0: too far);
    - with `classes`, `by_class`: the silhouette counts split by which pair's target camera cannot
      see the pixel (`occluded` on the true disparity): "neither", "horizontal", "vertical", "both",
      each {"band", "tri_missing", "tri_wrong", "hor_missing", "hor_wrong"}."""
    config = config or ev.Config()
    tot = dict.fromkeys(("shell", "shell_valid", "band", "tri_missing", "tri_wrong", "hor_missing", "hor_wrong"), 0)
    errs, signed, bad1 = [], [], []
    names = ("neither", "horizontal", "vertical", "both")
    by_class = {c: dict.fromkeys(("band", "tri_missing", "tri_wrong", "hor_missing", "hor_wrong"), 0) for c in names}
    for s in scenes:
        cams, depth, labels = s["rig"], s["depth"], s["labels"]
        f = cams[0].K[0, 0]
        fb = f * baseline_mm
        shell = labels > 0
        dmax = int(np.ceil(fb / config.stereo.min_depth_mm)) + 2
        band = silhouette_band(labels, depth, f, dmax + config.stereo.block_size // 2)
        tot["band"] += int(band.sum())
        tot["shell"] += int(shell.sum())
        if classes:
            dtrue = fb / depth
            cls = occluded(dtrue).astype(int) + 2 * occluded(dtrue, vertical=True)
            for k, c in enumerate(names):
                by_class[c]["band"] += int((band & (cls == k)).sum())
        for name, n in (("tri", 3), ("hor", 2)):
            z, _ = ev.stereo.range_from_trinocular(s["images"][:n], cams[:n], config)
            with np.errstate(divide="ignore", invalid="ignore"):
                wrong_px = np.abs(fb / z - fb / depth) > 1.0  # False where z is NaN
            found = np.isfinite(z)
            tot[name + "_missing"] += int((band & ~found).sum())
            tot[name + "_wrong"] += int((band & found & wrong_px).sum())
            if classes:
                for k, c in enumerate(names):
                    m = band & (cls == k)
                    by_class[c][name + "_missing"] += int((m & ~found).sum())
                    by_class[c][name + "_wrong"] += int((m & found & wrong_px).sum())
            if name == "tri":
                ok = shell & found
                tot["shell_valid"] += int(ok.sum())
                errs.append(np.abs(z - depth)[ok])
                signed.append((z - depth)[ok])
                bad1.append(wrong_px[ok])
    tri = tot["tri_missing"] + tot["tri_wrong"]
    hor = tot["hor_missing"] + tot["hor_wrong"]
    return {"median_mm": float(np.median(np.concatenate(errs))), "bias_mm": float(np.median(np.concatenate(signed))),
            "bad1": float(np.concatenate(bad1).mean()),
            "cover": tot["shell_valid"] / max(tot["shell"], 1), "sil_ratio": tri / max(hor, 1), **tot,
            **({"by_class": by_class} if classes else {})}
