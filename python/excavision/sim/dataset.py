"""Simulated BOP datasets (CONTRACT §4): what `excavision simulate` writes."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from ..errors import InvalidInputError
from ..io import DatasetWriter, GtObject
from .noise import RangeNoise, apply_range_noise
from .presets import PAPER_CONDITIONS, paper_scene, random_scene
from .scene import Scene

__all__ = ["PRESETS", "n_images", "preset_jobs", "preset_scenes", "write_simulated_dataset"]

PRESETS = ("paper", "random")
EXACT_DEPTH_SCALE = 0.05  # mm per PNG unit when the depth is written without noise (max 3276 mm)


def preset_jobs(preset: str, count: int, seed: int) -> Iterator[tuple[int, int, Callable[[], Scene]]]:
    """(scene_id, im_id, make_scene) of a preset, scenes built only when called. paper: one BOP
    scene per (condition, type) — 9 conditions x catalog types — holding `count` images of
    different seeds; random: scene 1 holding `count` random images."""
    if preset not in PRESETS:
        raise InvalidInputError(f"preset must be one of {PRESETS}, got {preset!r}")
    if count < 1:
        raise InvalidInputError(f"count must be >= 1, got {count}")
    if preset == "paper":
        from ..catalog import Catalog

        models = [m.id for m in Catalog.builtin()]
        scene_id = 0
        for cond in PAPER_CONDITIONS:
            for mid in models:
                scene_id += 1
                for im in range(count):
                    s = seed * 100003 + scene_id * 101 + im
                    yield scene_id, im, (lambda c=cond, m=mid, s=s: paper_scene(c, m, seed=s))
    else:
        for im in range(count):
            yield 1, im, (lambda s=seed * 100003 + im: random_scene(s))


def preset_scenes(preset: str, count: int, seed: int) -> Iterator[tuple[int, int, Scene]]:
    """(scene_id, im_id, scene) of a preset (see preset_jobs)."""
    for scene_id, im_id, make in preset_jobs(preset, count, seed):
        yield scene_id, im_id, make()


def n_images(preset: str, count: int) -> int:
    if preset == "paper":
        from ..catalog import Catalog

        return len(PAPER_CONDITIONS) * len(Catalog.builtin()) * count
    return count


def write_simulated_dataset(out: str | Path, preset: str = "paper", count: int = 1, seed: int = 0,
                            stereo: bool = True, depth_noise: bool = True, overwrite: bool = False,
                            progress: Callable[[int, int], None] | None = None) -> int:
    """Write a BOP dataset of simulated scenes; deterministic for (preset, count, seed).
    depth_noise: the stereo-like range noise with the paper's 1 mm gradation (depth_scale 1);
    otherwise the exact depth at depth_scale 0.05 mm. Returns the number of images."""
    total = n_images(preset, count)
    done = 0
    with DatasetWriter(out, overwrite=overwrite) as w:
        for scene_id, im_id, scene in preset_scenes(preset, count, seed):
            r = scene.render_depth()
            gt = scene.ground_truth(r)
            imgs = scene.render_stereo() if stereo else None
            if depth_noise:
                tex = scene.render_gray()
                depth = apply_range_noise(r.depth_mm, float(scene.camera.K[0][0]),
                                          np.random.default_rng([scene.seed, 4]), RangeNoise(), tex)
                scale = 1.0
            else:
                depth, scale = r.depth_mm, EXACT_DEPTH_SCALE
            objs = [GtObject(g["obj_id"], g["R_m2c"], g["t_m2c"], g["info"]) for g in gt]
            w.add_image(scene_id, im_id, scene.camera, depth, scale, objs, imgs, scene.rig() if stereo else None)
            done += 1
            if progress is not None:
                progress(done, total)
    return done
