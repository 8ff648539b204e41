"""The whole metal-finder loop: plan a line, read it, fuse, and scan again until a decision
(what `excavision demo` rehearses and the Monte-Carlo tests measure)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .fusion import FusionResult, fuse
from .hypotheses import Hypothesis
from .physics import Detector, TargetModel
from .readings import Readings
from .planning import next_line

__all__ = ["ScanOutcome", "scan_loop"]


@dataclass
class ScanOutcome:
    result: FusionResult
    lines: list[np.ndarray]
    readings: Readings


def scan_loop(hypotheses: list[Hypothesis], read_line: Callable[[np.ndarray, int], Readings], detector: Detector,
              max_lines: int = 3, p_other: float = 0.1, soil_z_mm: float = 0.0,
              known: TargetModel | None = None, known_bodies: list[Hypothesis] = ()) -> ScanOutcome:
    """`read_line(line_mm, k)` scans one line and returns its readings (a real sensor, or
    `simulate_readings` in a rehearsal). Stops at the first accept/escalate or after max_lines.
    `known` (their metal) and `known_bodies` (their keep-out) are the image's other detections."""
    lines: list[np.ndarray] = []
    parts: list[Readings] = []
    posterior = None
    audit: list[dict] = []
    result = None
    for k in range(max_lines):
        line = next_line(hypotheses, posterior, detector, lines, soil_z_mm, known_bodies)
        lines.append(line)
        r = read_line(line, k)
        parts.append(Readings(r.coil_mm, r.value, np.full(len(r.value), k)))
        readings = Readings(np.vstack([p.coil_mm for p in parts]), np.concatenate([p.value for p in parts]),
                            np.concatenate([p.line for p in parts]))
        result = fuse(hypotheses, readings, detector, p_other=p_other, lines_left=max_lines - k - 1,
                      previous_audit=audit, known=known)
        audit = result.audit
        posterior = result.posterior
        if result.decision != "scan_again":
            break
    return ScanOutcome(result, lines, readings)
