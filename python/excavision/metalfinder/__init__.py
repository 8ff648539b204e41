"""Metal-finder fusion (issue 8; paper Section 2, Fig. 2): when the camera sees only part of a
shell, the candidate poses of the hidden part are settled by a metal finder scanning around them.

    hyps = hypotheses_from_detection(detection)          # from a report (CONTRACT §5)
    p = plan(hyps, Detector())                           # scan lines, band width, keep-out
    result = fuse(hyps, readings, Detector())            # posterior, flags, decision
"""
from .fusion import Fit, FusionResult, fit_hypothesis, fit_other, fuse
from .hypotheses import Hypothesis, hypotheses_from_detection
from .physics import Detector, TargetModel, dipole_count, loop_field, volume_weights
from .planning import band_width_mm, candidate_lines, keep_out, line_score, next_line, plan, shell_target, simulate_readings
from .loop import ScanOutcome, scan_loop
from .truth import target_from_truth
from .readings import Readings, read_readings_csv, write_readings_csv

__all__ = [
    "Detector", "Fit", "FusionResult", "Hypothesis", "Readings", "ScanOutcome", "TargetModel", "scan_loop", "band_width_mm", "candidate_lines",
    "fit_hypothesis", "fit_other", "fuse", "hypotheses_from_detection", "keep_out", "line_score", "loop_field",
    "next_line", "plan", "read_readings_csv", "shell_target", "simulate_readings", "target_from_truth",
    "dipole_count", "volume_weights", "write_readings_csv",
]
