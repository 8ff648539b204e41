"""A simulated pit: soil, catalog bodies placed by position / heading / inclination / exposed ratio,
the reference camera and the trinocular rig; renders and per-object ground truth."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _core
from ..catalog import Catalog
from ..errors import InvalidInputError
from ..types import BodyOfRevolution, Camera, Pose
from . import geometry as geo
from .soil import SoilSpec, footprint_on_plane, make_soil

__all__ = ["PlacedObject", "DepthRender", "Scene", "trinocular_rig"]

END_MARGIN_FRACTION = 0.05  # an end is "visible" when pixels within 5 % of the length of it are
END_MIN_PIXELS = 5          # ... seen on at least this many pixels


def trinocular_rig(camera: Camera, baseline_mm: float = 100.0) -> list[Camera]:
    """Reference camera, horizontal camera (+baseline along image x) and vertical camera
    (+baseline along image y), same K and orientation (CONTRACT §4, camera 0 = depth camera)."""
    if not np.isfinite(baseline_mm) or baseline_mm <= 0:
        raise InvalidInputError(f"baseline_mm must be finite and > 0, got {baseline_mm}")
    R = np.asarray(camera.R_w2c, float)
    c0 = np.asarray(camera.center_world, float)
    cams = [camera]
    for axis in (0, 1):
        c = c0 + baseline_mm * R[axis, :]  # row `axis` of R_w2c = image axis in world coordinates
        cams.append(Camera(np.asarray(camera.K), camera.width, camera.height, R, -R @ c))
    return cams


@dataclass
class PlacedObject:
    model: BodyOfRevolution
    pose_m2w: Pose
    theta: float                      # inclination of the axis above the horizontal (rad)
    phi: float                        # heading from +x towards +y (rad)
    exposed_ratio: float              # measured (paper definition) at the final placement
    requested_exposed_ratio: float | None
    stacked_with: set[int] = field(default_factory=set)  # objects it may touch / rest on

    @property
    def centre_world(self) -> np.ndarray:
        return np.asarray(self.pose_m2w.t) + 0.5 * self.model.length_mm * np.asarray(self.pose_m2w.R)[:, 2]

    @property
    def axis_world(self) -> np.ndarray:
        return np.asarray(self.pose_m2w.R)[:, 2].copy()


@dataclass
class DepthRender:
    depth_mm: np.ndarray      # (H, W) float32 z-depth, NaN where nothing is hit
    labels: np.ndarray        # (H, W) int32, 0 = soil/nothing, k = object k-1
    points_world: np.ndarray  # (H, W, 3) float32
    normals_world: np.ndarray  # (H, W, 3) float32


class Scene:
    """Build with add_object / add_support, then render_depth / render_stereo / ground_truth.

    soil: a SoilSpec (drawn from the scene seed), an existing _core.sim.HeightField, or None
    for the nominal plane z = 0 (still a height field, flat).
    """

    def __init__(self, camera: Camera | None = None, soil: SoilSpec | Any | None = None,
                 catalog: Catalog | None = None, seed: int = 0):
        self.camera = camera if camera is not None else Camera.paper_rig()
        self.catalog = catalog if catalog is not None else Catalog.builtin()
        self.seed = int(seed)
        footprint_on_plane(self.camera, 0.0)  # raises when the camera looks away from the soil
        if soil is None:
            soil = SoilSpec.flat()
        if isinstance(soil, SoilSpec):
            soil = make_soil(soil, self.camera, np.random.default_rng([self.seed, 1]))
        elif not isinstance(soil, _core.sim.HeightField):
            raise InvalidInputError(f"soil must be a SoilSpec, a HeightField or None, got {type(soil).__name__}")
        self.soil = soil
        self.objects: list[PlacedObject] = []
        self.condition = 0  # paper condition 1..9 of a preset scene; 0 = none

    # ------------------------------------------------------------------ building
    def _model(self, model: int | str | BodyOfRevolution) -> BodyOfRevolution:
        if isinstance(model, BodyOfRevolution):
            return model
        try:
            return self.catalog[model]
        except KeyError as exc:
            raise InvalidInputError(str(exc.args[0])) from None

    def add_object(self, model: int | str | BodyOfRevolution, x_mm: float, y_mm: float, phi: float = 0.0,
                   theta: float = 0.0, exposed_ratio: float | None = 1.0, z_mm: float | None = None,
                   stacked_with: tuple[int, ...] = (), lowest_z_mm: float | None = None) -> int:
        """Place a body with its centre (half-way along the axis) at (x, y), heading phi and
        inclination theta (radians, nose upwards for theta > 0). Its height comes from the
        requested exposed ratio, or from z_mm (centre height) or lowest_z_mm (world z of its
        lowest point, paper Fig. 13) when one of those is given. Raises
        InvalidInputError for a ratio outside [0, 1], a centre outside the view, or an overlap
        with another object that is not in `stacked_with`. Returns the object's index."""
        m = self._model(model)
        if z_mm is not None and lowest_z_mm is not None:
            raise InvalidInputError("add_object: give z_mm or lowest_z_mm, not both")
        vals = [x_mm, y_mm, phi, theta] + [v for v in (z_mm, lowest_z_mm) if v is not None]
        if not all(np.isfinite(v) for v in vals):
            raise InvalidInputError("add_object: position, heights and angles must be finite")
        if not -np.pi / 2 <= theta <= np.pi / 2:
            raise InvalidInputError(f"add_object: theta must be in [-90, 90] deg, got {np.degrees(theta):.1f}")
        if lowest_z_mm is not None:
            lo, _ = geo.z_range(m, geo.pose_from_centre(m, np.zeros(3), geo.axis_world(theta, phi)))
            z_mm = float(lowest_z_mm - lo)
        if z_mm is None and exposed_ratio is None:
            raise InvalidInputError("add_object: give exposed_ratio or z_mm")
        if exposed_ratio is not None and not (np.isfinite(exposed_ratio) and 0.0 <= exposed_ratio <= 1.0):
            raise InvalidInputError(f"add_object: exposed ratio must be in [0, 1], got {exposed_ratio}")
        for j in stacked_with:
            if not 0 <= j < len(self.objects):
                raise InvalidInputError(f"add_object: stacked_with index {j} is not an object of the scene")
        a = geo.axis_world(theta, phi)
        if z_mm is None:
            z_mm = geo.solve_centre_height(m, x_mm, y_mm, a, self.soil, float(exposed_ratio))
            requested = float(exposed_ratio)
        else:
            requested = None
        pose = geo.pose_from_centre(m, np.array([x_mm, y_mm, z_mm]), a)
        self._check_in_view(m, pose)
        k = len(self.objects)
        for j, other in enumerate(self.objects):
            if j in stacked_with:
                continue
            if geo.bodies_intersect(m, pose, other.model, other.pose_m2w):
                raise InvalidInputError(
                    f"object {k} ('{m.name}' at x={x_mm:.0f}, y={y_mm:.0f} mm) intersects object {j} "
                    f"('{other.model.name}') and the two are not stacked")
        obj = PlacedObject(m, pose, float(theta), float(phi), geo.exposed_ratio(m, pose, self.soil), requested,
                           set(stacked_with))
        self.objects.append(obj)
        for j in stacked_with:
            self.objects[j].stacked_with.add(k)
        return k

    def add_neighbour(self, ref: int, model: int | str | BodyOfRevolution | None = None, distance_mm: float = 150.0,
                      relative_heading: float = 0.0, height_mm: float | None = None, theta: float = 0.0,
                      exposed_ratio: float | None = 1.0, side: float = 1.0) -> int:
        """Neighbour of object `ref` (paper Figs 14-15): centre at horizontal distance
        `distance_mm` from ref's centre, perpendicular to ref's heading (on `side` +1 = left of
        the heading, -1 = right), heading ref.phi + relative_heading, inclination theta; its
        centre `height_mm` above ref's centre when given, else buried to `exposed_ratio`."""
        if not 0 <= ref < len(self.objects):
            raise InvalidInputError(f"add_neighbour: no object {ref}")
        if not (np.isfinite(distance_mm) and distance_mm > 0):
            raise InvalidInputError(f"add_neighbour: distance_mm must be > 0, got {distance_mm}")
        r = self.objects[ref]
        c = r.centre_world
        perp = np.sign(side or 1.0) * np.array([-np.sin(r.phi), np.cos(r.phi)])
        x, y = c[:2] + distance_mm * perp
        z = None if height_mm is None else float(c[2] + height_mm)
        return self.add_object(model if model is not None else r.model, float(x), float(y), r.phi + relative_heading,
                               theta, exposed_ratio=exposed_ratio if z is None else None, z_mm=z)

    def add_support(self, upper: int, model: int | str | BodyOfRevolution | None = None,
                    relative_heading: float = np.pi / 2) -> int:
        """Stack: put a horizontal body under object `upper` so that `upper` rests on it. The
        support crosses under the upper body's axis at `relative_heading`; of several crossing
        places along the upper body, the one where the support, touching the upper body from
        below without overlapping it (found by bisection on its height, lying on the soil at
        most), sits highest. Its exposed ratio is whatever that height gives (recorded)."""
        if not 0 <= upper < len(self.objects):
            raise InvalidInputError(f"add_support: no object {upper}")
        up = self.objects[upper]
        m = self._model(model if model is not None else up.model)
        a_up = up.axis_world
        base = np.asarray(up.pose_m2w.t)
        phi = up.phi + relative_heading
        a = geo.axis_world(0.0, phi)
        best = None
        # Candidate crossings under the upper body, up to under its upper end (a nose or base
        # resting on the support); keep the one where the touching support sits highest.
        for frac in np.linspace(0.4, 1.0, 13):
            p = base + frac * up.model.length_mm * a_up
            x, y = float(p[0]), float(p[1])
            z = self._support_height(m, x, y, a, up)
            if z is not None and (best is None or z > best[2]):  # touching supports only
                best = (x, y, z)
        if best is None:
            raise InvalidInputError(f"add_support: cannot fit a support under object {upper}")
        x, y, z = best
        return self.add_object(m, x, y, phi, 0.0, exposed_ratio=None, z_mm=z, stacked_with=(upper,))

    def _support_height(self, m: BodyOfRevolution, x: float, y: float, a: np.ndarray, up: PlacedObject) -> float | None:
        """Highest centre height at which the support touches the upper body from below without
        overlapping it, by bisection; None when it lies on the soil without touching (no stack
        there) or cannot be fitted."""
        z_hi = geo.solve_centre_height(m, x, y, a, self.soil, 1.0)

        def overlaps(z: float) -> bool:
            return geo.bodies_intersect(m, geo.pose_from_centre(m, np.array([x, y, z]), a), up.model, up.pose_m2w,
                                        tol_mm=0.0)

        if not overlaps(z_hi):
            return None
        z_lo = z_hi - 2.0 * m.max_radius_mm
        for _ in range(6):
            if not overlaps(z_lo):
                break
            z_lo -= 2.0 * m.max_radius_mm
        else:
            return None
        for _ in range(18):
            mid = 0.5 * (z_lo + z_hi)
            if overlaps(mid):
                z_hi = mid
            else:
                z_lo = mid
        return z_lo

    def _check_in_view(self, m: BodyOfRevolution, pose: Pose) -> None:
        c = np.asarray(pose.t) + 0.5 * m.length_mm * np.asarray(pose.R)[:, 2]
        pc = np.asarray(self.camera.world_to_camera(c))
        if pc[2] > 0:
            u, v = self.camera.project(pc)
            if 0 <= u <= self.camera.width - 1 and 0 <= v <= self.camera.height - 1:
                return
        raise InvalidInputError(f"'{m.name}' centred at {np.round(c, 1).tolist()} mm is outside the camera's view")

    # ------------------------------------------------------------------ rendering
    def _models_poses(self) -> tuple[list[BodyOfRevolution], list[Pose]]:
        return [o.model for o in self.objects], [o.pose_m2w for o in self.objects]

    def render_depth(self, camera: Camera | None = None) -> DepthRender:
        """Exact z-depth, labels, world points and normals seen by `camera` (default: reference)."""
        models, poses = self._models_poses()
        out = _core.sim.render(camera or self.camera, self.soil, models, poses, True)
        return DepthRender(out["depth_mm"], out["labels"], out["points_world"], out["normals_world"])

    def rig(self, baseline_mm: float = 100.0) -> list[Camera]:
        return trinocular_rig(self.camera, baseline_mm)

    def shading(self) -> Any:
        sh = _core.sim.ShadingParams()
        sh.seed = int(np.random.default_rng([self.seed, 2]).integers(1, 2**62))
        return sh

    def render_gray(self, camera: Camera | None = None, shading: Any | None = None) -> np.ndarray:
        """Noise-free grey (float32, 0..255) of `camera`: texture and Lambertian shading."""
        models, poses = self._models_poses()
        return _core.sim.render_gray(camera or self.camera, self.soil, models, poses, shading or self.shading())

    def render_stereo(self, baseline_mm: float = 100.0, sensor_noise: float = 2.0) -> list[np.ndarray]:
        """Three 8-bit grey images of the trinocular rig with Gaussian sensor noise (grey levels)."""
        if not np.isfinite(sensor_noise) or sensor_noise < 0:
            raise InvalidInputError(f"sensor_noise must be finite and >= 0, got {sensor_noise}")
        sh = self.shading()
        imgs = []
        for c, cam in enumerate(self.rig(baseline_mm)):
            g = self.render_gray(cam, sh)
            rng = np.random.default_rng([self.seed, 3, c])
            g = g + rng.normal(0.0, sensor_noise, g.shape) if sensor_noise > 0 else g
            imgs.append(np.clip(np.rint(g), 0, 255).astype(np.uint8))
        return imgs

    # ------------------------------------------------------------------ truth
    def ground_truth(self, render: DepthRender | None = None) -> list[dict]:
        """Per object: poses (model-to-camera and model-to-world), exposed ratio, visible fraction,
        pixel counts, which ends are visible, lowest/highest point, metal-finder dipoles."""
        if render is None:
            render = self.render_depth()
        Rwc, twc = np.asarray(self.camera.R_w2c), np.asarray(self.camera.t_w2c)
        out = []
        for k, o in enumerate(self.objects):
            R, t = np.asarray(o.pose_m2w.R), np.asarray(o.pose_m2w.t)
            mask = render.labels == k + 1
            px_visib = int(mask.sum())
            try:
                alone = _core.sim.render(self.camera, None, [o.model], [o.pose_m2w], False)
                px_all = int((alone["labels"] == 1).sum())
            except InvalidInputError:  # the body alone is not in view at all
                px_all = 0
            pts = render.points_world[mask].astype(float)
            zm = (pts - t) @ R[:, 2]  # model-frame z of the visible hits
            L = o.model.length_mm
            margin = END_MARGIN_FRACTION * L
            lo, hi = geo.z_range(o.model, o.pose_m2w)
            dip, w = geo.dipoles(o.model, o.pose_m2w)
            out.append({
                "obj_id": int(o.model.id),
                "R_m2c": Rwc @ R,
                "t_m2c": Rwc @ t + twc,
                "info": {
                    "visib_fract": px_visib / px_all if px_all > 0 else 0.0,
                    "px_count_visib": px_visib,
                    "px_count_all": px_all,
                    "exposed_ratio": float(o.exposed_ratio),
                    "exposed_ratio_requested": o.requested_exposed_ratio,
                    "base_visible": bool(np.sum(zm <= margin) >= END_MIN_PIXELS),
                    "nose_visible": bool(np.sum(zm >= L - margin) >= END_MIN_PIXELS),
                    "theta_deg": float(np.degrees(o.theta)),
                    "phi_deg": float(np.degrees(o.phi)),
                    "position_mm": [float(v) for v in o.centre_world],
                    "axis": [float(v) for v in o.axis_world],
                    "R_m2w": [float(v) for v in R.ravel()],
                    "t_m2w": [float(v) for v in t],
                    "lowest_z_mm": lo,
                    "highest_z_mm": hi,
                    "dipoles_world_mm": [[float(v) for v in p] for p in dip],
                    "dipole_weights": [float(v) for v in w],
                    "stacked_with": sorted(int(j) for j in o.stacked_with),
                    "condition": int(self.condition),
                },
            })
        return out
