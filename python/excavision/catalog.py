"""Model catalog (CONTRACT §3): bodies of revolution in TOML, the built-in 75/90 mm shells,
validation with clear errors, and PLY mesh export for BOP `models/`."""
from __future__ import annotations

import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from . import _core
from .errors import FileFormatError, InvalidInputError
from .types import BodyOfRevolution

__all__ = ["Catalog", "write_ply_mesh"]

_REQUIRED = ("id", "name", "calibre_mm", "profile")
_KNOWN = set(_REQUIRED) | {"metal_finder"}
_MF_KNOWN = {"alpha_axial_m3", "alpha_transverse_m3"}


def _model_from_dict(entry: Any, where: str) -> BodyOfRevolution:
    if not isinstance(entry, dict):
        raise InvalidInputError(f"{where}: a [[model]] entry must be a table")
    unknown = sorted(set(entry) - _KNOWN)
    if unknown:
        raise InvalidInputError(f"{where}: unknown field(s) {', '.join(unknown)} (known: {', '.join(sorted(_KNOWN))})")
    missing = [k for k in _REQUIRED if k not in entry]
    if missing:
        raise InvalidInputError(f"{where}: missing field(s) {', '.join(missing)}")
    if not isinstance(entry["id"], int) or isinstance(entry["id"], bool):
        raise InvalidInputError(f"{where}: id must be an integer")
    if not isinstance(entry["name"], str):
        raise InvalidInputError(f"{where}: name must be a string")
    try:
        profile = np.asarray(entry["profile"], dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{where}: profile must be a list of [z, r] number pairs") from None
    if profile.ndim != 2 or profile.shape[1] != 2:
        raise InvalidInputError(f"{where}: profile must be a list of [z, r] pairs, got shape {profile.shape}")
    mf = entry.get("metal_finder", {})
    if not isinstance(mf, dict) or set(mf) - _MF_KNOWN:
        raise InvalidInputError(f"{where}: metal_finder takes only {sorted(_MF_KNOWN)}")
    try:
        return BodyOfRevolution(
            entry["id"],
            entry["name"],
            float(entry["calibre_mm"]),
            profile,
            float(mf.get("alpha_axial_m3", 0.0)),
            float(mf.get("alpha_transverse_m3", 0.0)),
        )
    except (TypeError, ValueError) as exc:  # InvalidInputError is a ValueError
        raise InvalidInputError(f"{where}: {exc}") from None


class Catalog:
    """An ordered, validated set of models (unique ids and names)."""

    def __init__(self, models: list[BodyOfRevolution]):
        self._models = list(models)
        _core.validate_catalog(self._models)

    @classmethod
    def builtin(cls) -> "Catalog":
        """The 75 mm and 90 mm shells shipped with the package."""
        return cls(_core.builtin_catalog())

    @classmethod
    def from_dict(cls, data: dict, source: str = "catalog") -> "Catalog":
        models = data.get("model") if isinstance(data, dict) else None
        if not isinstance(models, list) or not models:
            raise InvalidInputError(f"{source}: needs at least one [[model]] table")
        parsed = [_model_from_dict(m, f"{source}: model #{i + 1}") for i, m in enumerate(models)]
        try:
            return cls(parsed)
        except InvalidInputError as exc:
            raise InvalidInputError(f"{source}: {exc}") from None

    @classmethod
    def from_toml(cls, path: str | Path) -> "Catalog":
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FileFormatError(f"{path}: no such file") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"{path}: invalid TOML: {exc}") from None
        try:
            return cls.from_dict(data, str(path))
        except InvalidInputError as exc:
            raise FileFormatError(str(exc)) from None

    def to_dict(self) -> dict:
        out = []
        for m in self._models:
            entry: dict[str, Any] = {
                "id": m.id,
                "name": m.name,
                "calibre_mm": m.calibre_mm,
                "profile": [[float(z), float(r)] for z, r in m.profile],
            }
            if m.alpha_axial_m3 > 0 or m.alpha_transverse_m3 > 0:
                entry["metal_finder"] = {
                    "alpha_axial_m3": m.alpha_axial_m3,
                    "alpha_transverse_m3": m.alpha_transverse_m3,
                }
            out.append(entry)
        return {"model": out}

    def to_toml(self) -> str:
        # Written by hand so that each profile stays one readable line (tomli_w would put every
        # number on its own line); the output is checked to round-trip in the tests.
        parts = []
        for entry in self.to_dict()["model"]:
            head = {k: entry[k] for k in ("id", "name", "calibre_mm")}
            text = "[[model]]\n" + tomli_w.dumps(head)
            text += "profile = [" + ", ".join(f"[{z!r}, {r!r}]" for z, r in entry["profile"]) + "]\n"
            if "metal_finder" in entry:
                text += "[model.metal_finder]\n" + tomli_w.dumps(entry["metal_finder"])
            parts.append(text)
        return "\n".join(parts)

    def write_toml(self, path: str | Path, overwrite: bool = False) -> None:
        path = Path(path)
        if path.exists() and not overwrite:
            raise FileExistsError(f"{path}: exists; pass overwrite=True (--force) to replace it")
        path.write_text(self.to_toml(), encoding="utf-8")

    @property
    def models(self) -> list[BodyOfRevolution]:
        return list(self._models)

    def __len__(self) -> int:
        return len(self._models)

    def __iter__(self) -> Iterator[BodyOfRevolution]:
        return iter(self._models)

    def __getitem__(self, key: int | str) -> BodyOfRevolution:
        """By BOP obj_id (int) or by name (str)."""
        for m in self._models:
            if (isinstance(key, str) and m.name == key) or (not isinstance(key, str) and m.id == key):
                return m
        raise KeyError(f"no model {key!r} in catalog (ids {[m.id for m in self._models]})")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Catalog) and self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        inner = ", ".join(f"{m.id}:{m.name} ({m.calibre_mm:g} mm, {m.length_mm:g} mm long)" for m in self._models)
        return f"Catalog([{inner}])"

    def models_info(self) -> dict:
        """BOP models_info.json content: diameter and bounding box per obj_id (mm)."""
        info = {}
        for m in self._models:
            r, L = m.max_radius_mm, m.length_mm
            info[str(m.id)] = {
                "diameter": float(np.hypot(2 * r, L)),
                "min_x": -r, "min_y": -r, "min_z": 0.0,
                "size_x": 2 * r, "size_y": 2 * r, "size_z": L,
            }
        return info


def write_ply_mesh(path: str | Path, model: BodyOfRevolution, segments: int = 64, overwrite: bool = False) -> None:
    """Binary little-endian PLY of the model's surface (mm, model frame), as BOP expects."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: exists; pass overwrite=True (--force) to replace it")
    vertices, faces = model.tessellate(segments)
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"comment excavision model {model.id} {model.name}\n"
        f"element vertex {len(vertices)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    face_rec = np.zeros(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face_rec["n"] = 3
    face_rec["idx"] = faces
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(np.asarray(vertices, dtype="<f4").tobytes())
        f.write(face_rec.tobytes())
