"""Datasets and files (CONTRACT §4-5): BOP datasets with our `stereo/` extension, BOP results CSV,
the JSON report, depth PNG16/NPY, PCD/PLY clouds.

Readers check what they read and raise FileFormatError naming the file and the problem; writers
never overwrite an existing file unless `overwrite=True` (the CLI's `--force`).
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from . import _core
from .catalog import Catalog, write_ply_mesh
from .errors import FileFormatError, InvalidInputError
from .types import Camera

__all__ = [
    "Cloud", "Dataset", "DatasetWriter", "GtObject", "ImageRecord", "ResultRow",
    "read_cloud", "read_dataset", "read_depth", "read_depth_npy", "read_gray_png", "read_report",
    "read_results_csv", "write_dataset", "write_depth_png", "write_gray_png", "write_json", "write_report",
    "write_results_csv",
]

STEREO_CAMERAS = 3  # reference, horizontal, vertical (CONTRACT §4)


# ----------------------------------------------------------------------------- small helpers
def _check_new(path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: exists; pass overwrite=True (--force) to replace it")


def _load_json(path: Path) -> Any:
    text = _read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{path}: invalid JSON: {exc}") from None


def write_json(path: str | Path, data: Any, overwrite: bool = False) -> None:
    """Indented JSON, no NaN/inf (InvalidInputError), never over an existing file unless asked."""
    path = Path(path)
    _check_new(path, overwrite)
    try:
        text = json.dumps(data, indent=1, allow_nan=False)
    except ValueError as exc:
        raise InvalidInputError(f"{path}: non-finite number in JSON ({exc})") from None
    path.write_text(text + "\n", encoding="utf-8")




def _numbers(path: Path, where: str, value: Any, n: int) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in value
    ):
        raise FileFormatError(f"{path}: {where} must be a list of {n} numbers")
    a = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(a)):
        raise FileFormatError(f"{path}: {where} has non-finite numbers")
    return a


def _im_key(path: Path, key: str) -> int:
    if not key.isdigit():
        raise FileFormatError(f"{path}: image id '{key}' is not a non-negative integer")
    return int(key)


def _rotation(path: Path, where: str, value: Any) -> np.ndarray:
    R = _numbers(path, where, value, 9).reshape(3, 3)
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
        raise FileFormatError(f"{path}: {where} is not a rotation matrix")
    return R


def _flat(a: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(a, dtype=float).ravel()]


# ----------------------------------------------------------------------------- depth and images
def read_depth(path: str | Path, depth_scale: float = 1.0) -> np.ndarray:
    """Depth in mm (float32, NaN invalid) from a 16-bit PNG (value * depth_scale) or an NPY file."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        return read_depth_npy(path)
    return _core.io.read_depth_png(str(path), float(depth_scale))


def read_depth_npy(path: str | Path) -> np.ndarray:
    """A 2-D float NPY of z-depth in mm (NaN invalid); integer arrays are taken as mm with 0 invalid."""
    path = Path(path)
    try:
        a = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise FileFormatError(f"{path}: no such file") from None
    except (ValueError, OSError, EOFError) as exc:
        raise FileFormatError(f"{path}: not a readable NPY file ({exc})") from None
    if a.ndim != 2 or a.size == 0:
        raise FileFormatError(f"{path}: depth must be a non-empty 2-D array, got shape {a.shape}")
    if a.dtype.kind in "ui":
        depth = a.astype(np.float32)
        depth[a == 0] = np.nan
    elif a.dtype.kind == "f":
        depth = np.ascontiguousarray(a, dtype=np.float32)
    else:
        raise FileFormatError(f"{path}: depth dtype {a.dtype} is not a number type")
    try:
        _core.validate_depth(depth)
    except InvalidInputError as exc:
        raise FileFormatError(f"{path}: {exc}") from None
    return depth


def write_depth_png(path: str | Path, depth_mm: np.ndarray, depth_scale: float = 1.0, overwrite: bool = False) -> None:
    _core.io.write_depth_png(str(path), depth_mm, float(depth_scale), overwrite)


def read_gray_png(path: str | Path) -> np.ndarray:
    return _core.io.read_gray_png(str(path))


def write_gray_png(path: str | Path, image: np.ndarray, overwrite: bool = False) -> None:
    _core.io.write_gray_png(str(path), image, overwrite)


# ----------------------------------------------------------------------------- clouds
@dataclass
class Cloud:
    """Points in mm (N, 3); organised clouds keep their image grid (width x height)."""

    points_mm: np.ndarray
    labels: np.ndarray | None
    width: int
    height: int

    @property
    def organized(self) -> bool:
        return self.height > 1

    def depth_image(self) -> np.ndarray:
        """z of an organised cloud as a (H, W) float32 depth image in mm, NaN where missing."""
        if not self.organized:
            raise InvalidInputError("depth_image: the cloud is not organised (height 1)")
        z = self.points_mm[:, 2].reshape(self.height, self.width).astype(np.float32)
        z[~np.isfinite(z) | (z <= 0)] = np.nan
        return z

    def label_image(self) -> np.ndarray:
        if self.labels is None or not self.organized:
            raise InvalidInputError("label_image: the cloud has no labels or is not organised")
        return self.labels.reshape(self.height, self.width)

    def estimate_camera(self) -> Camera:
        """Pinhole intrinsics of an organised cloud, by least squares on u = fx*x/z + cx,
        v = fy*y/z + cy over its valid points (the cloud frame is the camera frame)."""
        if not self.organized:
            raise InvalidInputError("estimate_camera: the cloud is not organised")
        p = self.points_mm
        v, u = np.divmod(np.arange(len(p)), self.width)
        ok = np.all(np.isfinite(p), axis=1) & (p[:, 2] > 0)
        if ok.sum() < 10:
            raise InvalidInputError("estimate_camera: fewer than 10 valid points")
        a, b = p[ok, 0] / p[ok, 2], p[ok, 1] / p[ok, 2]
        fx, cx = np.linalg.lstsq(np.c_[a, np.ones_like(a)], u[ok], rcond=None)[0]
        fy, cy = np.linalg.lstsq(np.c_[b, np.ones_like(b)], v[ok], rcond=None)[0]
        return Camera(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), self.width, self.height)


def read_cloud(path: str | Path, units: str | None = None) -> Cloud:
    """PCD or PLY point cloud (through PCL). `units` of the file: "m" or "mm"; by default PCD is
    taken as metres (PCL's convention) and PLY as millimetres (BOP's). Points come back in mm."""
    path = Path(path)
    if units is None:
        units = "m" if path.suffix.lower() == ".pcd" else "mm"
    if units not in ("m", "mm"):
        raise InvalidInputError(f"read_cloud: units must be 'm' or 'mm', got {units!r}")
    points, labels, width, height = _core.io.read_cloud(str(path))
    if units == "m":
        points = points * 1000.0
    return Cloud(points, labels, int(width), int(height))


# ----------------------------------------------------------------------------- BOP datasets
@dataclass
class GtObject:
    obj_id: int
    R: np.ndarray  # model-to-camera 3x3
    t: np.ndarray  # mm
    info: dict[str, Any] = field(default_factory=dict)  # scene_gt_info entry (visib_fract, exposed_ratio, ...)


@dataclass
class ImageRecord:
    scene_id: int
    im_id: int
    camera: Camera
    depth_scale: float
    depth_mm: np.ndarray | None = None
    gt: list[GtObject] | None = None
    stereo_images: list[np.ndarray] | None = None
    stereo_cameras: list[Camera] | None = None


@dataclass
class Dataset:
    path: Path
    split: str
    catalog: Catalog
    images: list[ImageRecord]

    def image(self, scene_id: int, im_id: int) -> ImageRecord:
        for rec in self.images:
            if rec.scene_id == scene_id and rec.im_id == im_id:
                return rec
        raise KeyError(f"{self.path}: no image {scene_id}/{im_id} in split '{self.split}'")


def _camera_dict(cam: Camera) -> dict:
    return {"K": _flat(cam.K), "R_w2c": _flat(cam.R_w2c), "t_w2c": _flat(cam.t_w2c),
            "width": int(cam.width), "height": int(cam.height)}


def _camera_from_dict(path: Path, where: str, d: Any) -> Camera:
    if not isinstance(d, dict):
        raise FileFormatError(f"{path}: {where} must be an object")
    for key in ("K", "R_w2c", "t_w2c", "width", "height"):
        if key not in d:
            raise FileFormatError(f"{path}: {where}: missing field '{key}'")
    K = _numbers(path, f"{where} K", d["K"], 9).reshape(3, 3)
    R = _numbers(path, f"{where} R_w2c", d["R_w2c"], 9).reshape(3, 3)
    t = _numbers(path, f"{where} t_w2c", d["t_w2c"], 3)
    try:
        return Camera(K, int(d["width"]), int(d["height"]), R, t)
    except (TypeError, ValueError) as exc:
        raise FileFormatError(f"{path}: {where}: {exc}") from None


def _read_catalog(root: Path) -> Catalog:
    path = root / "models" / "catalog.toml"
    return Catalog.from_toml(path) if path.exists() else Catalog.builtin()


def read_dataset(path: str | Path, split: str = "test", load_images: bool = True) -> Dataset:
    """Read DATASET/<split>/<scene>/... (CONTRACT §4). With load_images=False only the JSON files
    are read (depth and stereo left as None) — what a job list needs."""
    root = Path(path)
    split_dir = root / split
    if not split_dir.is_dir():
        raise FileFormatError(f"{split_dir}: no such split directory")
    catalog = _read_catalog(root)
    ids = {m.id for m in catalog}
    images: list[ImageRecord] = []
    scene_dirs = sorted(p for p in split_dir.iterdir() if p.is_dir())
    for sdir in scene_dirs:
        if not sdir.name.isdigit():
            raise FileFormatError(f"{sdir}: scene directories must be named by a number (000001)")
        scene_id = int(sdir.name)
        cam_path = sdir / "scene_camera.json"
        cams = _core.io.read_scene_camera(str(cam_path))
        gt = _read_gt(sdir, cams, ids)
        stereo = _read_stereo_json(sdir, cams)
        for im_id in sorted(cams):
            camera, scale = cams[im_id]
            rec = ImageRecord(scene_id, im_id, camera, float(scale), gt=gt.get(im_id) if gt is not None else None,
                              stereo_cameras=stereo.get(im_id) if stereo is not None else None)
            if load_images:
                load_image_data(root / split, rec)
            images.append(rec)
    if not images:
        raise FileFormatError(f"{split_dir}: no scenes")
    return Dataset(root, split, catalog, images)


def load_image_data(split_dir: Path, rec: ImageRecord) -> ImageRecord:
    """Read the depth (and stereo images when the scene has them) of one record, checking sizes."""
    sdir = Path(split_dir) / f"{rec.scene_id:06d}"
    dpath = sdir / "depth" / f"{rec.im_id:06d}.png"
    depth = _core.io.read_depth_png(str(dpath), rec.depth_scale)
    if depth.shape != (rec.camera.height, rec.camera.width):
        raise FileFormatError(f"{dpath}: size {depth.shape[1]}x{depth.shape[0]} does not match scene_camera.json "
                              f"({rec.camera.width}x{rec.camera.height})")
    rec.depth_mm = depth
    if rec.stereo_cameras is not None:
        imgs = []
        for c, cam in enumerate(rec.stereo_cameras):
            ipath = sdir / "stereo" / f"{rec.im_id:06d}_{c}.png"
            img = _core.io.read_gray_png(str(ipath))
            if img.shape != (cam.height, cam.width):
                raise FileFormatError(f"{ipath}: size does not match scene_stereo.json")
            imgs.append(img)
        rec.stereo_images = imgs
    return rec


def _read_gt(sdir: Path, cams: dict, ids: set[int]) -> dict[int, list[GtObject]] | None:
    gpath = sdir / "scene_gt.json"
    if not gpath.exists():
        return None
    data = _load_json(gpath)
    if not isinstance(data, dict):
        raise FileFormatError(f"{gpath}: must be an object {{im_id: [objects]}}")
    ipath = sdir / "scene_gt_info.json"
    info = _load_json(ipath) if ipath.exists() else {}
    if not isinstance(info, dict):
        raise FileFormatError(f"{ipath}: must be an object {{im_id: [infos]}}")
    out: dict[int, list[GtObject]] = {}
    for key, objs in data.items():
        im_id = _im_key(gpath, key)
        if im_id not in cams:
            raise FileFormatError(f"{gpath}: image {im_id} is not in scene_camera.json")
        if not isinstance(objs, list):
            raise FileFormatError(f"{gpath}: image {im_id}: must be a list of objects")
        infos = info.get(key, [{}] * len(objs))
        if not isinstance(infos, list) or len(infos) != len(objs):
            raise FileFormatError(f"{ipath}: image {im_id}: has {len(infos) if isinstance(infos, list) else '?'} "
                                  f"entries, scene_gt.json has {len(objs)}")
        rows = []
        for n, (o, inf) in enumerate(zip(objs, infos)):
            where = f"image {im_id} object {n}"
            if not isinstance(o, dict) or not all(k in o for k in ("obj_id", "cam_R_m2c", "cam_t_m2c")):
                raise FileFormatError(f"{gpath}: {where}: needs obj_id, cam_R_m2c, cam_t_m2c")
            if not isinstance(o["obj_id"], int) or isinstance(o["obj_id"], bool):
                raise FileFormatError(f"{gpath}: {where}: obj_id must be an integer, got {o['obj_id']!r}")
            if o["obj_id"] not in ids:
                raise FileFormatError(f"{gpath}: {where}: obj_id {o['obj_id']} is not in the catalog {sorted(ids)}")
            if not isinstance(inf, dict):
                raise FileFormatError(f"{ipath}: {where}: must be an object")
            rows.append(GtObject(int(o["obj_id"]), _rotation(gpath, f"{where} cam_R_m2c", o["cam_R_m2c"]),
                                 _numbers(gpath, f"{where} cam_t_m2c", o["cam_t_m2c"], 3), dict(inf)))
        out[im_id] = rows
    return out


def _read_stereo_json(sdir: Path, cams: dict) -> dict[int, list[Camera]] | None:
    spath = sdir / "scene_stereo.json"
    if not spath.exists():
        return None
    data = _load_json(spath)
    if not isinstance(data, dict):
        raise FileFormatError(f"{spath}: must be an object {{im_id: {{cameras: [...]}}}}")
    out = {}
    for key, entry in data.items():
        im_id = _im_key(spath, key)
        if im_id not in cams:
            raise FileFormatError(f"{spath}: image {im_id} is not in scene_camera.json")
        cl = entry.get("cameras") if isinstance(entry, dict) else None
        if not isinstance(cl, list) or len(cl) != STEREO_CAMERAS:
            raise FileFormatError(f"{spath}: image {im_id}: 'cameras' must list {STEREO_CAMERAS} cameras")
        out[im_id] = [_camera_from_dict(spath, f"image {im_id} camera {c}", d) for c, d in enumerate(cl)]
        # CONTRACT §4: camera 0 of the rig is the depth image's camera (identify --source stereo
        # computes the range in camera 0 and identifies it with scene_camera.json's camera)
        c0, ref = out[im_id][0], cams[im_id][0]
        same = (c0.width == ref.width and c0.height == ref.height
                and np.allclose(c0.K, ref.K, rtol=1e-6, atol=1e-6)
                and np.allclose(c0.R_w2c, ref.R_w2c, atol=1e-6)
                and np.allclose(c0.t_w2c, ref.t_w2c, rtol=1e-6, atol=1e-3))
        if not same:
            raise FileFormatError(f"{spath}: image {im_id}: camera 0 differs from scene_camera.json's camera "
                                  "(camera 0 of the rig must be the depth image's camera)")
    return out


class DatasetWriter:
    """Writes a BOP dataset image by image; JSON files are written by `close()` (or on leaving a
    `with` block without an exception).

    Without `overwrite` it refuses to write into an existing scene, or over model files of another
    catalog (or of a BOP dataset without our catalog.toml), before writing anything. With
    `overwrite` (`--force`) the dataset is replaced: the split's scene directories (six-digit
    names) and our model files (catalog.toml, models_info.json, obj_*.ply) are deleted first, so
    nothing of an earlier dataset is read back as if it were new."""

    def __init__(self, path: str | Path, catalog: Catalog | None = None, split: str = "test",
                 overwrite: bool = False, mesh_segments: int = 64):
        self.root = Path(path)
        self.split = split
        self.catalog = catalog or Catalog.builtin()
        self.overwrite = overwrite
        self._scenes: dict[int, dict[str, dict]] = {}
        if overwrite:
            self._clear()
        self._write_models(mesh_segments)

    def _model_files(self) -> list[Path]:
        mdir = self.root / "models"
        if not mdir.is_dir():
            return []
        return sorted(p for p in [mdir / "catalog.toml", mdir / "models_info.json", *mdir.glob("obj_*.ply")]
                      if p.is_file())

    def _clear(self) -> None:
        import re
        import shutil

        split_dir = self.root / self.split
        if split_dir.is_dir():
            for d in split_dir.iterdir():
                if d.is_dir() and re.fullmatch(r"\d{6}", d.name):
                    shutil.rmtree(d)
        for f in self._model_files():
            f.unlink()

    def _write_models(self, segments: int) -> None:
        mdir = self.root / "models"
        toml_path = mdir / "catalog.toml"
        if toml_path.exists() and not self.overwrite:
            if Catalog.from_toml(toml_path) != self.catalog:
                raise FileExistsError(f"{toml_path}: exists with another catalog; pass overwrite=True (--force)")
            return
        existing = self._model_files()
        if existing and not self.overwrite:
            raise FileExistsError(f"{mdir}: holds model files ({', '.join(p.name for p in existing[:3])}"
                                  f"{', ...' if len(existing) > 3 else ''}) but no catalog.toml; "
                                  "pass overwrite=True (--force) to replace them")
        mdir.mkdir(parents=True, exist_ok=True)
        self.catalog.write_toml(toml_path, overwrite=True)
        write_json(mdir / "models_info.json", self.catalog.models_info(), overwrite=True)
        for m in self.catalog:
            write_ply_mesh(mdir / f"obj_{m.id:06d}.ply", m, segments, overwrite=True)

    def add_image(self, scene_id: int, im_id: int, camera: Camera, depth_mm: np.ndarray, depth_scale: float = 1.0,
                  gt: Iterable[GtObject] | None = None, stereo_images: list[np.ndarray] | None = None,
                  stereo_cameras: list[Camera] | None = None) -> None:
        if scene_id < 0 or im_id < 0:
            raise InvalidInputError("scene_id and im_id must be >= 0")
        sdir = self.root / self.split / f"{scene_id:06d}"
        scene = self._scenes.get(scene_id)
        if scene is None:
            if sdir.exists() and any(sdir.iterdir()) and not self.overwrite:
                raise FileExistsError(f"{sdir}: scene exists; pass overwrite=True (--force) to replace it")
            (sdir / "depth").mkdir(parents=True, exist_ok=True)
            scene = self._scenes[scene_id] = {"camera": {}, "gt": {}, "gt_info": {}, "stereo": {}}
        key = str(im_id)
        if key in scene["camera"]:
            raise InvalidInputError(f"image {scene_id}/{im_id} was already added")
        depth_mm = np.asarray(depth_mm)
        if depth_mm.shape != (camera.height, camera.width):
            raise InvalidInputError(f"depth shape {depth_mm.shape} does not match the camera "
                                    f"({camera.height}, {camera.width})")
        _core.io.write_depth_png(str(sdir / "depth" / f"{im_id:06d}.png"), depth_mm, float(depth_scale), True)
        scene["camera"][key] = {"cam_K": _flat(camera.K), "depth_scale": float(depth_scale),
                                "cam_R_w2c": _flat(camera.R_w2c), "cam_t_w2c": _flat(camera.t_w2c),
                                "width": int(camera.width), "height": int(camera.height)}
        if gt is not None:
            gt = list(gt)
            ids = {m.id for m in self.catalog}
            for o in gt:
                if o.obj_id not in ids:
                    raise InvalidInputError(f"gt obj_id {o.obj_id} is not in the catalog {sorted(ids)}")
            scene["gt"][key] = [{"obj_id": int(o.obj_id), "cam_R_m2c": _flat(o.R), "cam_t_m2c": _flat(o.t)} for o in gt]
            scene["gt_info"][key] = [_jsonable(o.info) for o in gt]
        if (stereo_images is None) != (stereo_cameras is None):
            raise InvalidInputError("stereo_images and stereo_cameras go together")
        if stereo_images is not None:
            if len(stereo_images) != STEREO_CAMERAS or len(stereo_cameras) != STEREO_CAMERAS:
                raise InvalidInputError(f"stereo needs {STEREO_CAMERAS} images and cameras")
            (sdir / "stereo").mkdir(exist_ok=True)
            for c, (img, cam) in enumerate(zip(stereo_images, stereo_cameras)):
                if np.asarray(img).shape != (cam.height, cam.width):
                    raise InvalidInputError(f"stereo image {c} shape does not match its camera")
                _core.io.write_gray_png(str(sdir / "stereo" / f"{im_id:06d}_{c}.png"), img, True)
            scene["stereo"][key] = {"cameras": [_camera_dict(c) for c in stereo_cameras]}

    def close(self) -> None:
        for scene_id, scene in self._scenes.items():
            sdir = self.root / self.split / f"{scene_id:06d}"
            write_json(sdir / "scene_camera.json", scene["camera"], True)
            if scene["gt"]:
                write_json(sdir / "scene_gt.json", scene["gt"], True)
                write_json(sdir / "scene_gt_info.json", scene["gt_info"], True)
            if scene["stereo"]:
                write_json(sdir / "scene_stereo.json", scene["stereo"], True)
        self._scenes = {}

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            raise InvalidInputError(f"gt info '{k}' is not finite")
        out[k] = v
    return out


def write_dataset(path: str | Path, dataset: Dataset, overwrite: bool = False) -> None:
    """Write every image of `dataset` (with its depth loaded) to a BOP dataset at `path`."""
    with DatasetWriter(path, dataset.catalog, dataset.split, overwrite) as w:
        for rec in dataset.images:
            if rec.depth_mm is None:
                raise InvalidInputError(f"image {rec.scene_id}/{rec.im_id} has no depth loaded")
            w.add_image(rec.scene_id, rec.im_id, rec.camera, rec.depth_mm, rec.depth_scale, rec.gt,
                        rec.stereo_images, rec.stereo_cameras)


# ----------------------------------------------------------------------------- results
RESULTS_HEADER = ["scene_id", "im_id", "obj_id", "score", "R", "t", "time"]


@dataclass
class ResultRow:
    """One line of the BOP results CSV: model-to-camera R, t (mm), seconds for the whole image."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray
    time: float


def write_results_csv(path: str | Path, rows: Iterable[ResultRow], overwrite: bool = False) -> None:
    path = Path(path)
    _check_new(path, overwrite)
    lines = [",".join(RESULTS_HEADER)]
    for r in rows:
        R, t = np.asarray(r.R, float).reshape(9), np.asarray(r.t, float).reshape(3)
        vals = [r.score, r.time, *R, *t]
        if not all(math.isfinite(v) for v in vals):
            raise InvalidInputError(f"result {r.scene_id}/{r.im_id}/{r.obj_id} has non-finite numbers")
        lines.append(f"{int(r.scene_id)},{int(r.im_id)},{int(r.obj_id)},{float(r.score)!r},"
                     f"{' '.join(repr(float(x)) for x in R)},{' '.join(repr(float(x)) for x in t)},{float(r.time)!r}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_results_csv(path: str | Path) -> list[ResultRow]:
    path = Path(path)
    text = _read_text(path)
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header != RESULTS_HEADER:
        raise FileFormatError(f"{path}: header must be {','.join(RESULTS_HEADER)}, got {header}")
    rows = []
    for n, rec in enumerate(reader, start=2):
        if not rec:
            continue
        try:
            if len(rec) != len(RESULTS_HEADER):
                raise ValueError(f"{len(rec)} columns")
            R = np.array([float(x) for x in rec[4].split()])
            t = np.array([float(x) for x in rec[5].split()])
            if R.size != 9 or t.size != 3:
                raise ValueError("R needs 9 numbers and t 3")
            row = ResultRow(int(rec[0]), int(rec[1]), int(rec[2]), float(rec[3]), R.reshape(3, 3), t, float(rec[6]))
        except ValueError as exc:
            raise FileFormatError(f"{path}: line {n}: {exc}") from None
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise FileFormatError(f"{path}: line {n}: non-finite pose")
        if not (math.isfinite(row.score) and math.isfinite(row.time) and row.time >= 0):
            raise FileFormatError(f"{path}: line {n}: score and time must be finite (time >= 0)")
        _rotation(path, f"line {n}: R", R.ravel().tolist())
        rows.append(row)
    return rows


_DETECTION_KEYS = ("id", "obj_id", "name", "score", "R", "t", "position_mm", "axis", "theta_deg", "phi_deg",
                   "covariance", "observable", "candidates")


def _read_text(path: Path) -> str:
    """A UTF-8 text file, with typed errors for the ways reading it can fail."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileFormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FileFormatError(f"{path}: is a directory, not a file") from None
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"{path}: not UTF-8 text (byte {exc.start})") from None


def _check_detection(path: Path, where: str, det: dict) -> None:
    if not isinstance(det["obj_id"], int) or isinstance(det["obj_id"], bool):
        raise FileFormatError(f"{path}: {where}.obj_id must be an integer")
    if not isinstance(det["name"], str):
        raise FileFormatError(f"{path}: {where}.name must be a string")
    _numbers(path, f"{where}.score", [det["score"]], 1)
    _numbers(path, f"{where}.R", det["R"], 9)
    for key in ("t", "position_mm", "axis"):
        _numbers(path, f"{where}.{key}", det[key], 3)
    if not np.isclose(np.linalg.norm(det["axis"]), 1.0, atol=1e-3):
        raise FileFormatError(f"{path}: {where}.axis must be a unit vector")
    cov = det["covariance"]
    if not (isinstance(cov, list) and len(cov) == 5 and all(isinstance(r, list) for r in cov)):
        raise FileFormatError(f"{path}: {where}.covariance must be a 5 x 5 list of lists (position 3 + axis 2)")
    for k, row in enumerate(cov):
        _numbers(path, f"{where}.covariance[{k}]", row, 5)
    obs = det["observable"]
    if not (isinstance(obs, dict) and all(isinstance(obs.get(k), bool) for k in ("axial", "nose_sign"))):
        raise FileFormatError(f"{path}: {where}.observable must hold booleans axial and nose_sign")
    cands = det["candidates"]
    if not isinstance(cands, list):
        raise FileFormatError(f"{path}: {where}.candidates must be a list")
    for k, c in enumerate(cands):
        w = f"{where}.candidates[{k}]"
        if not isinstance(c, dict) or any(key not in c for key in ("position_mm", "axis", "weight")):
            raise FileFormatError(f"{path}: {w} needs position_mm, axis and weight")
        _numbers(path, f"{w}.position_mm", c["position_mm"], 3)
        _numbers(path, f"{w}.axis", c["axis"], 3)
        _numbers(path, f"{w}.weight", [c["weight"]], 1)
        if "obj_id" in c and (not isinstance(c["obj_id"], int) or isinstance(c["obj_id"], bool)):
            raise FileFormatError(f"{path}: {w}.obj_id must be an integer (the candidate's catalog type), "
                                  f"got {c['obj_id']!r}")


def _check_report(path: Path, data: Any) -> None:
    if not isinstance(data, dict) or not isinstance(data.get("images"), list):
        raise FileFormatError(f"{path}: a report is {{\"images\": [...]}}")
    seen = set()
    for i, img in enumerate(data["images"]):
        if not isinstance(img, dict) or not all(k in img for k in ("scene_id", "im_id", "stage_ms", "detections")):
            raise FileFormatError(f"{path}: images[{i}] needs scene_id, im_id, stage_ms, detections")
        if not isinstance(img["detections"], list):
            raise FileFormatError(f"{path}: images[{i}].detections must be a list")
        for j, det in enumerate(img["detections"]):
            missing = [k for k in _DETECTION_KEYS if not isinstance(det, dict) or k not in det]
            if missing:
                raise FileFormatError(f"{path}: images[{i}].detections[{j}] misses {', '.join(missing)}")
            _check_detection(path, f"detection {det['id']!r}", det)
            if det["id"] in seen:
                raise FileFormatError(f"{path}: detection id {det['id']!r} appears twice")
            seen.add(det["id"])


def write_report(path: str | Path, report: dict, overwrite: bool = False) -> None:
    """The JSON report of CONTRACT §5 (checked before writing)."""
    path = Path(path)
    _check_report(path, report)
    write_json(path, report, overwrite)


def read_report(path: str | Path) -> dict:
    path = Path(path)
    data = _load_json(path)
    _check_report(path, data)
    return data


def find_detection(report: dict, detection_id: str) -> dict:
    for img in report["images"]:
        for det in img["detections"]:
            if det["id"] == detection_id:
                return det
    raise KeyError(f"no detection {detection_id!r} in the report")
