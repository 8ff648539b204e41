"""Figures of every stage for one image (`excavision show`, CONTRACT §6): the range image, the
seeds (histogram threshold, binary image, components, centres), the segments, each object's
points in its fitted axis frame beside the catalog profile and the paper method's slice centres,
and the fitted models rendered back into the image with their residuals.

Everything heavy runs in the native core (segmentation, identify, the paper axis, rendering);
this module only arranges arrays for matplotlib (Agg backend, no display needed).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import _core, io
from .catalog import Catalog
from .config import Config
from .errors import InvalidInputError

__all__ = ["segment_points_world", "show_image", "FIGURES"]

FIGURES = ("range.png", "seeds.png", "segments.png", "axes.png", "models.png")


def segment_points_world(depth_mm: np.ndarray, camera, mask: np.ndarray) -> np.ndarray:
    """(N, 3) world points (mm) of the valid pixels of `mask` (pinhole back-projection, OpenCV
    convention: x right, y down, z forward; p_world = R_w2cᵀ (p_cam - t_w2c))."""
    d = np.asarray(depth_mm)
    m = np.asarray(mask, dtype=bool) & np.isfinite(d)
    if d.shape != m.shape:
        raise InvalidInputError(f"mask shape {m.shape} differs from the depth image's {d.shape}")
    v, u = np.nonzero(m)
    z = d[v, u].astype(np.float64)
    K = np.asarray(camera.K)
    x = (u - K[0, 2] - K[0, 1] * (v - K[1, 2]) / K[1, 1]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    pc = np.c_[x, y, z]
    R, t = np.asarray(camera.R_w2c), np.asarray(camera.t_w2c).reshape(3)
    return (pc - t) @ R


def _model(catalog: Catalog, obj_id: int):
    for m in catalog.models:
        if m.id == obj_id:
            return m
    raise InvalidInputError(f"object id {obj_id} is not in the catalog")


def _render(camera, models, poses_m2w) -> dict:
    return _core.sim.render(camera, None, list(models), list(poses_m2w), False)


def _gt_poses_m2w(rec: io.ImageRecord) -> list:
    """Ground-truth model-to-world poses from the dataset's model-to-camera ones."""
    from .types import Pose

    Rw, tw = np.asarray(rec.camera.R_w2c), np.asarray(rec.camera.t_w2c).reshape(3)
    out = []
    for g in rec.gt or []:
        R = Rw.T @ np.asarray(g.R)
        t = Rw.T @ (np.asarray(g.t).reshape(3) - tw)
        out.append(Pose(R, t))
    return out


def show_image(dataset: str | Path, scene_id: int, im_id: int, out: str | Path, split: str = "test",
               source: str = "depth", config: Config | None = None, force: bool = False, roi=None) -> list[Path]:
    """Write the stage figures (FIGURES) of image `scene_id/im_id` to directory `out`; returns the
    paths. Existing figures are only replaced with `force`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .axis_paper import paper_axis
    from .identify import identify
    from .segment import seeds as find_seeds
    from .sim.geometry import pose_from_centre

    if source not in ("depth", "stereo"):
        raise InvalidInputError(f"source must be 'depth' or 'stereo', got {source!r}")
    config = config or Config()
    ds = io.read_dataset(dataset, split, load_images=False)
    rec = ds.image(scene_id, im_id)
    io.load_image_data(Path(dataset) / split, rec)
    out = Path(out)
    paths = [out / name for name in FIGURES]
    clash = [str(p) for p in paths if p.exists()]
    if clash and not force:
        raise FileExistsError(f"{', '.join(clash)}: exists; pass --force to replace")
    out.mkdir(parents=True, exist_ok=True)

    if source == "stereo":
        if rec.stereo_images is None:
            raise InvalidInputError(f"{dataset}: image {scene_id}/{im_id} has no stereo/ images")
        from .stereo import range_from_trinocular

        depth, _ = range_from_trinocular(rec.stereo_images, rec.stereo_cameras, config)
    else:
        depth = rec.depth_mm
    cam = rec.camera
    catalog = ds.catalog
    config = config.for_source(source)  # the stereo range's own segmentation height
    result = identify(depth, cam, catalog, config, roi=roi)
    labels = result.labels
    title = f"scene {scene_id} image {im_id} ({source})"

    # 1. range image (and the reference camera's grey image for stereo)
    n = 2 if source == "stereo" else 1
    fig, ax = plt.subplots(1, n, figsize=(6.5 * n, 4.8), squeeze=False)
    im = ax[0, 0].imshow(depth, cmap="viridis")
    fig.colorbar(im, ax=ax[0, 0], label="z-depth (mm)")
    ax[0, 0].set_title(f"range image, {np.isfinite(depth).mean():.0%} valid")
    if n == 2:
        ax[0, 1].imshow(rec.stereo_images[0], cmap="gray")
        ax[0, 1].set_title("reference camera")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(paths[0], dpi=100)
    plt.close(fig)

    # 2. seeds: histogram + threshold, binary image, components and centres
    s = find_seeds(depth, config, roi=roi)
    fig, ax = plt.subplots(1, 3, figsize=(17, 4.8))
    if np.isfinite(s.threshold_mm):  # paper 4.3 (1): histogram of depth, the nearest fraction kept
        edges = s.histogram_origin_mm + s.bin_width_mm * np.arange(len(s.histogram) + 1)
        ax[0].stairs(s.histogram, edges)
        ax[0].axvline(s.threshold_mm, color="r", label=f"threshold {s.threshold_mm:.0f} mm ({s.kept_fraction:.0%})")
        ax[0].set_xlabel("depth (mm)")
    else:  # seed_rule "soil_height": heights above the fitted soil, seeds above min_seed_height_mm
        h = s.height_mm[np.isfinite(s.height_mm)]
        ax[0].hist(h, bins=np.arange(np.floor(h.min()), np.ceil(h.max()) + 1.0, 1.0) if h.size else 10,
                   histtype="step")
        ax[0].set_yscale("log")
        ax[0].axvline(config.segment.min_seed_height_mm, color="r",
                      label=f"seed height {config.segment.min_seed_height_mm:.0f} mm")
        ax[0].set_xlabel(f"height above the soil (mm; soil σ {s.soil_sigma_mm:.1f} mm)")
    ax[0].set_ylabel("pixels")
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"seed rule {config.segment.seed_rule}")
    ax[1].imshow(s.binary, cmap="gray")
    ax[1].set_title("binary image")
    ax[2].imshow(np.ma.masked_equal(s.components, 0), cmap="tab20", interpolation="nearest")
    if len(s.centroids):
        ax[2].plot(s.centroids[:, 0], s.centroids[:, 1], "k+", ms=12, mew=2, label="centre of gravity")
        ax[2].plot(s.points[:, 0], s.points[:, 1], "o", mfc="w", mec="k", ms=5, label="seed pixel")
        ax[2].legend(fontsize=8)
    ax[2].set_title(f"components > {config.segment.min_seed_area_px} px: {len(s.points)} seeds")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(paths[1], dpi=100)
    plt.close(fig)

    # 3. segments, and the objects' visible pixels from their fitted bodies
    fig, axes = plt.subplots(1, 2, figsize=(15, 5.5))
    ax = axes[1]
    ax.imshow(depth, cmap="gray")
    obj = result.object_labels if result.object_labels is not None else np.zeros_like(labels)
    ax.imshow(np.ma.masked_equal(obj, 0), cmap="tab20", alpha=0.6, interpolation="nearest")
    for k_det, d in enumerate(result.detections, start=1):
        if (obj == k_det).any():
            v, u = np.nonzero(obj == k_det)
            ax.text(u.mean(), v.mean(), d.name, color="k", fontsize=9, ha="center",
                    bbox=dict(fc="w", alpha=0.7, lw=0))
    ax.set_title("object pixels: fitted bodies in front of the soil, not occluded")
    ax = axes[0]
    ax.imshow(depth, cmap="gray")
    ax.imshow(np.ma.masked_equal(labels, 0), cmap="tab20", alpha=0.6, interpolation="nearest")
    for lab in np.unique(labels[labels > 0]):
        v, u = np.nonzero(labels == lab)
        ax.text(u.mean(), v.mean(), str(lab), color="k", fontsize=9, ha="center",
                bbox=dict(fc="w", alpha=0.7, lw=0))
    ax.set_title(f"segments ({config.segment.method}): {len(np.unique(labels[labels > 0]))}; "
                 f"{result.stage_ms.get('segment', float('nan')):.0f} ms")
    fig.tight_layout()
    fig.savefig(paths[2], dpi=100)
    plt.close(fig)

    # 4. each detection's points in its axis frame, the profile, the paper method's slice centres
    dets = result.detections
    k = max(1, len(dets))
    fig, axes = plt.subplots(k, 1, figsize=(9, 3.2 * k), squeeze=False)
    centre_cam = -np.asarray(cam.R_w2c).T @ np.asarray(cam.t_w2c).reshape(3)
    for a, d in zip(axes[:, 0], dets):
        m = _model(catalog, d.obj_id)
        c, u_ax = np.asarray(d.position_mm), np.asarray(d.axis)
        P = segment_points_world(depth, cam, labels == d.segment_label)
        sa = (P - c) @ u_ax
        r = np.linalg.norm(P - c - np.outer(sa, u_ax), axis=1)
        a.plot(sa, r, ".", ms=1.5, color="0.4", label=f"segment {d.segment_label}: {len(P)} points")
        prof = np.asarray(m.profile)
        a.plot(prof[:, 0] - 0.5 * m.length_mm, prof[:, 1], "r-", lw=1.5, label=f"{m.name} profile (fitted)")
        if not d.observable.axial:
            a.axvspan(d.axial_min_mm - 0.5 * m.length_mm, d.axial_max_mm + 0.5 * m.length_mm, color="orange",
                      alpha=0.12, label="admissible slide (axial not observable)")
        pa = paper_axis(P, centre_cam, 0.5 * m.calibre_mm, config) if len(P) >= 10 else None
        if pa is not None and pa.found:
            C = np.array([sl.center_world for sl in pa.slices if sl.status == "ellipse"]).reshape(-1, 3)
            if len(C):
                sc = (C - c) @ u_ax
                rc = np.linalg.norm(C - c - np.outer(sc, u_ax), axis=1)
                ang = math.degrees(math.acos(min(1.0, abs(float(np.dot(pa.direction, u_ax))))))
                a.plot(sc, rc, "bx", ms=5, label=f"paper: ellipse centres (axis {ang:.1f}° from ours)")
        elif pa is not None:
            a.text(0.01, 0.9, f"paper method: no axis ({pa.reason})", transform=a.transAxes, color="b", fontsize=8)
        theta, phi = _core.axis_angles(u_ax)
        a.set_title(f"{d.name} (confidence {d.type_confidence:.2f}, runner-up id {d.runner_up_obj_id}); "
                    f"θ {math.degrees(theta):.1f}°, φ {math.degrees(phi):.1f}°, rms {d.rms_mm:.2f} mm; "
                    f"axial {'ok' if d.observable.axial else 'NOT observable'}, "
                    f"nose {'ok' if d.observable.nose_sign else 'NOT observable'}", fontsize=8)
        a.set_xlabel("along the fitted axis from the model centre (mm, base → nose)")
        a.set_ylabel("distance from the axis (mm)")
        a.set_ylim(0, max(1.6 * m.max_radius_mm, float(np.percentile(r, 99)) if len(r) else 0))
        a.legend(fontsize=7, loc="upper right")
    if not dets:
        axes[0, 0].text(0.5, 0.5, "no detections" + (f": {'; '.join(result.notes)}" if result.notes else ""),
                        ha="center", transform=axes[0, 0].transAxes)
    fig.tight_layout()
    fig.savefig(paths[3], dpi=100)
    plt.close(fig)

    # 5. the fitted models rendered back into the image; the residual; the ground truth if any
    fig, ax = plt.subplots(1, 2, figsize=(14, 5))
    ax[0].imshow(depth, cmap="gray")
    resid = np.full(depth.shape, np.nan, np.float32)
    if dets:
        models = [_model(catalog, d.obj_id) for d in dets]
        poses = [pose_from_centre(m, d.position_mm, d.axis) for m, d in zip(models, dets)]
        rd = _render(cam, models, poses)
        fit_depth, fit_lab = rd["depth_mm"], rd["labels"]
        resid = np.where(fit_lab > 0, depth - fit_depth, np.nan)
        ax[0].contour(fit_lab > 0, levels=[0.5], colors="r", linewidths=1.2)
        for d, m in zip(dets, models):
            for cand in d.candidates:
                p = np.asarray(cand.position_mm)
                uv = cam.project(cam.world_to_camera(p))
                ax[0].plot(uv[0], uv[1], "c^", ms=6)
            uv = cam.project(cam.world_to_camera(np.asarray(d.position_mm)))
            ax[0].text(uv[0], uv[1], m.name, color="r", fontsize=8)
    gt_poses = _gt_poses_m2w(rec)
    if gt_poses:
        gmodels = [_model(catalog, g.obj_id) for g in rec.gt]
        gl = _render(cam, gmodels, gt_poses)["labels"]
        ax[0].contour(gl > 0, levels=[0.5], colors="lime", linewidths=0.8, linestyles="dashed")
    ax[0].set_title("fitted models (red), truth (green dashed), candidates (cyan)")
    lim = float(np.nanpercentile(np.abs(resid), 98)) if np.isfinite(resid).any() else 1.0
    im = ax[1].imshow(resid, cmap="coolwarm", vmin=-lim, vmax=lim)
    fig.colorbar(im, ax=ax[1], label="observed - model (mm); < 0: in front of the model")
    ax[1].set_title("residual over the fitted models")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(paths[4], dpi=100)
    plt.close(fig)
    return paths
