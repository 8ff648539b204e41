"""Scene presets: the nine experimental conditions of the paper's Section 6 and randomised scenes."""
from __future__ import annotations

import numpy as np

from ..catalog import Catalog
from ..errors import InvalidInputError
from ..types import Camera
from .scene import Scene
from .soil import SoilSpec

__all__ = ["PAPER_CONDITIONS", "paper_scene", "random_scene"]

# condition -> (description, objects, theta_deg, exposed ratio); Section 6 of the paper.
PAPER_CONDITIONS: dict[int, tuple[str, int, float, float]] = {
    1: ("single, lying", 1, 0.0, 1.0),
    2: ("single, 70 % exposed", 1, 0.0, 0.7),
    3: ("single, inclined 30 deg, 50 %", 1, 30.0, 0.5),
    4: ("single, inclined 30 deg, 40 %", 1, 30.0, 0.4),
    5: ("single, inclined 60 deg, 50 %", 1, 60.0, 0.5),
    6: ("single, upright 90 deg, 20 %", 1, 90.0, 0.2),
    7: ("two side by side, parallel (phi 0 deg), lying", 2, 0.0, 1.0),
    8: ("two side by side, relative heading 30 deg, lying", 2, 0.0, 1.0),
    9: ("stacked: upper inclined 30 deg, 50 %, on a lower one", 2, 30.0, 0.5),
}


def _paper_soil(rng: np.random.Generator) -> SoilSpec:
    return SoilSpec(roughness_mm=float(rng.uniform(0.4, 1.2)), bumps=int(rng.integers(0, 3)), bump_height_mm=8.0,
                    clods=int(rng.integers(5, 25)))


def paper_scene(condition: int, model: int | str = 1, seed: int = 0, camera: Camera | None = None,
                catalog: Catalog | None = None, soil: SoilSpec | None = None) -> Scene:
    """One scene of paper condition 1..9 for `model`; the seed draws position, heading, soil,
    neighbour distance and texture. The scene records `condition`."""
    if condition not in PAPER_CONDITIONS:
        raise InvalidInputError(f"paper condition must be one of 1..9, got {condition}")
    rng = np.random.default_rng([int(seed), 100 + int(condition)])
    spec = soil if soil is not None else _paper_soil(rng)
    scene = Scene(camera, spec, catalog, seed=int(seed) * 1000 + int(condition))
    scene.condition = int(condition)
    m = scene._model(model)
    _, n, theta_deg, exposed = PAPER_CONDITIONS[condition]
    theta = np.radians(theta_deg)
    phi = float(rng.uniform(-np.pi, np.pi))
    x, y = float(rng.uniform(-50, 50)), float(rng.uniform(-40, 40))
    if condition <= 6:
        scene.add_object(m, x, y, phi, theta, exposed)
    elif condition in (7, 8):
        rel = 0.0 if condition == 7 else np.radians(30.0) * rng.choice([-1.0, 1.0])
        d = 2 * m.max_radius_mm + float(rng.uniform(40, 120) if condition == 7 else rng.uniform(110, 170))
        for _ in range(20):
            scene.objects.clear()
            k = scene.add_object(m, x, y, phi, theta, exposed)
            try:
                scene.add_neighbour(k, m, d, rel, theta=theta, exposed_ratio=exposed)
                break
            except InvalidInputError:
                d += 20.0  # the pair touches: move apart
        else:
            raise InvalidInputError(f"paper condition {condition}: could not place two separate objects")
    else:
        k = scene.add_object(m, x, y, phi, theta, exposed)
        scene.add_support(k, m, np.pi / 2 + float(rng.uniform(-0.35, 0.35)))
    return scene


def random_scene(seed: int = 0, camera: Camera | None = None, catalog: Catalog | None = None) -> Scene:
    """1-4 objects of random type, inclination 0-90 deg, exposure 15-100 %, with neighbours and
    stacks, on random soil (sometimes with a pit wall)."""
    rng = np.random.default_rng([int(seed), 200])
    spec = SoilSpec(roughness_mm=float(rng.uniform(0.3, 2.0)), bumps=int(rng.integers(0, 5)),
                    clods=int(rng.integers(0, 40)), pit_wall=bool(rng.random() < 0.3))
    scene = Scene(camera, spec, catalog, seed=int(seed))
    scene.condition = 0
    models = list(scene.catalog)
    n = int(rng.integers(1, 5))
    attempts = 0
    while len(scene.objects) < n and attempts < 60:
        attempts += 1
        m = models[int(rng.integers(len(models)))]
        theta = float(np.radians(rng.uniform(0, 90)))
        exposed = 1.0 if rng.random() < 0.2 else float(rng.uniform(0.15, 1.0))
        kind = rng.random() if scene.objects else 1.0
        try:
            if kind < 0.25:  # neighbour of an existing object
                k = int(rng.integers(len(scene.objects)))
                ref = scene.objects[k]
                d = ref.model.max_radius_mm + m.max_radius_mm + float(rng.uniform(20, 150))
                scene.add_neighbour(k, m, d, float(np.radians(rng.uniform(-45, 45))),
                                    theta=theta if rng.random() < 0.5 else 0.0, exposed_ratio=exposed,
                                    side=float(rng.choice([-1.0, 1.0])))
            elif kind < 0.45:  # a support under an inclined object without one
                ups = [k for k, o in enumerate(scene.objects) if o.theta > np.radians(15) and not o.stacked_with
                       and o.exposed_ratio > 0.3]
                if not ups:
                    continue
                scene.add_support(ups[int(rng.integers(len(ups)))], m, np.pi / 2 + float(rng.uniform(-0.5, 0.5)))
            else:
                scene.add_object(m, float(rng.uniform(-250, 250)), float(rng.uniform(-160, 160)),
                                 float(rng.uniform(-np.pi, np.pi)), theta, exposed)
        except InvalidInputError:
            continue  # overlapping or out of view: draw again
    if not scene.objects:
        raise InvalidInputError(f"random scene {seed}: could not place any object")
    return scene
