"""Metal-finder readings: what a sensor logger writes (CONTRACT §6): CSV `x_mm,y_mm,z_mm,value`,
coil centre in the world frame, in acquisition order; an optional `line` column numbers the
scan lines (otherwise a line ends where the coil jumps)."""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FileFormatError, InvalidInputError

__all__ = ["Readings", "read_readings_csv", "write_readings_csv"]

COLUMNS = ["x_mm", "y_mm", "z_mm", "value"]


@dataclass
class Readings:
    coil_mm: np.ndarray  # (N, 3) world, coil centre
    value: np.ndarray    # (N,)
    line: np.ndarray     # (N,) int, 0..L-1 in acquisition order

    @classmethod
    def from_array(cls, data: np.ndarray, line: np.ndarray | None = None, spacing_mm: float = 10.0) -> "Readings":
        """(N, 4) x, y, z, value -> Readings, checked (see `validate`)."""
        a = np.asarray(data, dtype=float)
        if a.ndim != 2 or a.shape[1] != 4:
            raise InvalidInputError(f"readings must be an (N, 4) array of x_mm, y_mm, z_mm, value; got {a.shape}")
        if len(a) == 0:
            raise InvalidInputError("readings are empty")
        if line is None:
            line = split_lines(a[:, :3], spacing_mm)
        r = cls(a[:, :3].copy(), a[:, 3].copy(), np.asarray(line, dtype=int).copy())
        r.validate(spacing_mm)
        return r

    @property
    def n_lines(self) -> int:
        return int(self.line.max()) + 1

    def validate(self, spacing_mm: float = 10.0) -> None:
        n = len(self.value)
        if n == 0:
            raise InvalidInputError("readings are empty")
        if not (np.all(np.isfinite(self.coil_mm)) and np.all(np.isfinite(self.value))):
            bad = int(np.flatnonzero(~(np.isfinite(self.coil_mm).all(1) & np.isfinite(self.value)))[0])
            raise InvalidInputError(f"readings have NaN or inf (first at row {bad})")
        if self.line.shape != (n,) or self.line.min() < 0 or np.any(np.diff(self.line) < 0):
            raise InvalidInputError("line numbers must be non-negative and non-decreasing (acquisition order)")
        if n >= 2:
            extent = np.ptp(self.coil_mm[:, :2], axis=0).max()
            if extent < 5.0:
                raise InvalidInputError(f"readings span only {extent:.3g} mm: positions must be in millimetres "
                                        "(metres given?)")
        for k in range(self.n_lines):
            idx = np.flatnonzero(self.line == k)
            if len(idx) < 3:
                raise InvalidInputError(f"line {k} has {len(idx)} readings; a line needs at least 3")
            steps = np.linalg.norm(np.diff(self.coil_mm[idx], axis=0), axis=1)
            if np.median(steps) > 10 * spacing_mm or np.mean(steps > 5 * spacing_mm) > 0.2:
                raise InvalidInputError(f"line {k}: consecutive readings jump (median step {np.median(steps):.0f} mm);"
                                        " readings must be in acquisition order along the scan lines")

    def slope_per_mm(self) -> np.ndarray:
        """|dV/ds| along each line (central differences), for the position-error noise term."""
        out = np.zeros_like(self.value)
        for k in range(self.n_lines):
            idx = np.flatnonzero(self.line == k)
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.coil_mm[idx], axis=0), axis=1))])
            if np.ptp(s) > 0:
                out[idx] = np.abs(np.gradient(self.value[idx], s + 1e-9 * np.arange(len(s))))
        return out

    def select_lines(self, lines) -> "Readings":
        keep = np.isin(self.line, list(lines))
        _, new = np.unique(self.line[keep], return_inverse=True)
        return Readings(self.coil_mm[keep], self.value[keep], new)


def split_lines(coil_mm: np.ndarray, spacing_mm: float) -> np.ndarray:
    """Number the lines: a new one starts where the coil moves more than 3 spacings at once."""
    if len(coil_mm) < 2:
        return np.zeros(len(coil_mm), dtype=int)
    steps = np.linalg.norm(np.diff(coil_mm, axis=0), axis=1)
    return np.concatenate([[0], np.cumsum(steps > 3 * spacing_mm)])


def read_readings_csv(path: str | Path, spacing_mm: float = 10.0) -> Readings:
    path = Path(path)
    from ..io import _read_text

    text = _read_text(path)
    rows = list(csv.reader(text.splitlines()))
    if not rows or [c.strip() for c in rows[0][:4]] != COLUMNS:
        raise FileFormatError(f"{path}: header must start with {','.join(COLUMNS)}")
    header = [c.strip() for c in rows[0]]
    has_line = "line" in header
    body = [r for r in rows[1:] if r]
    try:
        data = np.array([[float(r[i]) for i in range(4)] for r in body], dtype=float).reshape(-1, 4)
        line = np.array([int(r[header.index("line")]) for r in body]) if has_line else None
    except (ValueError, IndexError) as exc:
        raise FileFormatError(f"{path}: bad row ({exc})") from None
    try:
        return Readings.from_array(data, line, spacing_mm)
    except InvalidInputError as exc:
        raise FileFormatError(f"{path}: {exc}") from None


def write_readings_csv(path: str | Path, readings: Readings, overwrite: bool = False) -> None:
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: exists; pass overwrite=True (--force) to replace it")
    lines = [",".join(COLUMNS + ["line"])]
    for (x, y, z), v, k in zip(readings.coil_mm, readings.value, readings.line):
        lines.append(f"{x:.3f},{y:.3f},{z:.3f},{float(v)!r},{int(k)}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
