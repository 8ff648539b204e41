"""Configuration: pydantic mirror of the C++ `excavision::Config` (cpp/include/excavision/config.hpp).

Defaults are the paper's; tests/python/test_config.py checks that both sides carry the same ones.
TOML in and out (`Config.from_toml`, `Config.to_toml`, `excavision config dump`).
"""
from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from . import _core
from .errors import FileFormatError, InvalidInputError

__all__ = ["Config", "SegmentConfig", "AxisConfig", "StereoConfig", "MatchConfig"]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class SegmentConfig(_Section):
    """Paper Section 4.3: histogram seeds and the dynamic-threshold watershed."""

    method: Literal["paper", "markers"] = "markers"
    nearest_fraction: float = Field(0.20, gt=0.0, le=1.0)
    min_seed_area_px: int = Field(150, ge=1)
    max_area_step_px: int = Field(1300, ge=1)
    # The stop rule waits until the water is this far below the region's minimum
    # (0 = the paper's literal rule; see config.hpp).
    min_growth_mm: float = Field(5.0, ge=0.0)
    level_step_mm: float = Field(1.0, gt=0.0)
    connectivity: Literal[4, 8] = 8
    smoothing_radius_px: int = Field(1, ge=0)
    min_region_area_px: int = Field(150, ge=1)
    # "nearest_fraction": paper 4.3 (1); "soil_height" (default): seeds stand min_seed_height_mm
    # above a soil plane fitted in the depth image (see config.hpp).
    seed_rule: Literal["soil_height", "nearest_fraction"] = "soil_height"
    min_seed_height_mm: float = Field(6.0, gt=0.0)
    # "soil_height" only (see config.hpp): local soil window (0 = plane only), background marker
    # height, height a kept label must reach, depth step that splits seeds (0 = off), distance
    # within which NaN pixels take the nearest label (0 = never).
    soil_window_px: int = Field(100, ge=0)  # wider than the objects in pixels (100: the paper rig's shells)
    # The same window in mm at the soil's depth, used instead of soil_window_px when the camera is
    # known (ev.identify, ev.segment(camera=...)): px = round(mm * fx / soil depth at the image
    # centre); 0 = always soil_window_px. 136.3 mm = 100 px at the paper rig (fx 513.5, 700 mm).
    # It scales with the distance, not with the objects: the mOSD Kinect views need ~380 mm.
    soil_window_mm: float = Field(136.3, ge=0.0, allow_inf_nan=False)
    background_height_mm: float = Field(3.5, allow_inf_nan=False)
    min_object_height_mm: float = Field(16.0, allow_inf_nan=False)
    min_elongated_height_mm: float = Field(10.0, ge=0.0, allow_inf_nan=False)  # ... or this when elongated (shell-shaped)
    jump_mm: float = Field(8.0, ge=0.0)
    fill_invalid_px: int = Field(3, ge=0)
    # labels wholly within this many px of the image border are dropped (a pit wall's foot; 0 = keep)
    border_band_px: int = Field(16, ge=0)


class AxisConfig(_Section):
    """Paper Section 4.4 (`paper`) or the known-radius robust fit (`robust`, default)."""

    method: Literal["robust", "paper"] = "robust"
    slice_step_mm: float = Field(8.0, gt=0.0)
    slice_half_width_mm: float = Field(2.0, gt=0.0)
    conic_method: Literal["ls", "taubin", "renormalization", "hyper", "fns", "geometric", "circle"] = (
        "renormalization"
    )


class StereoConfig(_Section):
    """Paper Sections 4.1-4.2: SAD block matching."""

    block_size: int = Field(15, ge=3)
    # The disparity range's near end. The camera is 700 mm above the soil and the longest catalog
    # body standing fully exposed (90 mm shell, 335 mm) reaches ~365 mm: 400 cut such tops off
    # (random seed 24 image 21: a standing shell missed on stereo, nearest detection 151 mm away;
    # found at 0.8 mm with 330). With the partial stripes (a pair takes part along the image side
    # for the disparities it can evaluate, in the matcher and in the slanted refinement) the wider
    # range costs next to no accuracy on the simulator's paper scenes (bench/stereo_sim_accuracy.py,
    # 18 scenes): 400 -> 330 cover 0.9519 -> 0.9507, median 0.4870 -> 0.4852 mm, bad-1 1.213 ->
    # 1.183 % (before the partial stripes, 400: 0.9523, 0.4960 mm, 1.330 %). 330 rather than 300
    # (0.9500, 0.4846 mm, 1.165 %): 35 mm of margin over the tallest body without widening the
    # stripes (and the matcher's work) further.
    min_depth_mm: float = Field(330.0, gt=0.0)
    max_depth_mm: float = Field(900.0, gt=0.0)
    subpixel: Literal["equiangular", "parabola", "none"] = "equiangular"
    prefilter: Literal["sobel", "none"] = "sobel"
    prefilter_cap: int = Field(31, ge=1, le=127)
    texture_threshold: int = Field(10, ge=0)
    uniqueness_ratio: int = Field(11, ge=0, le=99)
    lr_max_diff: int = Field(1, ge=-1)
    lr_keep_occluded: bool = True  # trinocular: occluded in the horizontal view is not a mismatch
    speckle_window_px: int = Field(100, ge=0)
    speckle_range_px: float = Field(2.0, ge=0.0)
    window_correction: bool = True  # remove the window-average (curvature) bias of the SAD window
    window_correction_smoothing_px: int = Field(7, ge=1)  # ... and average over this odd window, bias-free
    # slanted-plane (PatchMatch stereo) refinement in a band around discontinuities and holes: the
    # SAD window's fattening at occlusion edges and holes next to a surface (shell bad-1 on the
    # simulator 2.5 -> 1.4 %); ~6-7x StereoBM's time per range image on top of the matcher's 0.8x
    slanted_refinement: bool = True
    slanted_iterations: int = Field(3, ge=1, le=100)  # ... its red-black propagation sweeps
    # ... its hole fill follows the plane's slope (the plane met at the nearest valid pixel, not at
    # the hole; the neighbours' tolerance grows with the slope): fills holes on steep shell limbs,
    # the largest cause of the silhouette bad pixels (bench/stereo_silhouette_causes.py). 18 paper
    # scenes: ratio 0.770 -> 0.686, bad-1 1.183 -> 1.076 %, cover 0.9507 -> 0.9623, median 0.4852
    # -> 0.4941 mm; no cost in time. Off: its new fills on the soil beside shells are mostly wrong
    # (211 of 304 > 1 px off); end to end (paper, random 23 and 24, stereo) found, false and
    # confident-wrong the same or better, but random 24 pose RMS y 2.2 -> 3.0 mm, MSSD 5.5 -> 5.8.
    slanted_follow_slope: bool = False
    # second SAD pass in a band around discontinuities and holes, before the slanted refinement,
    # against foreground fattening: "shiftable" windows (the least-cost window containing the
    # pixel, Bobick & Intille) or "multiple" windows (centre + best 4 of 8 sub-windows,
    # Hirschmueller 2002); "centred" = none. Off: on the simulator's paper scenes they fill most
    # silhouette holes but put shell limbs onto the soil (bad-1 1.33 -> 2.24 / 1.98 %)
    support_windows: Literal["centred", "shiftable", "multiple"] = "centred"
    # segment.min_object_height_mm on this matcher's range images (identify/show --source stereo):
    # its window rounds small peaks off (a nose tip 20 % out: 16-19 mm smoothed, 28-31 on exact depth)
    segment_min_object_height_mm: float = Field(13.0, allow_inf_nan=False)
    # match.min_elongated_protrusion_mm on them: a low strip is rounded off too (the lower shell of
    # a stack, paper condition 9: 13 mm out on exact depth, 9.6 mm on this matcher's range)
    match_min_elongated_protrusion_mm: float = Field(8.0, ge=0.0, allow_inf_nan=False)


class MatchConfig(_Section):
    """Issue 6: sliding the catalog profile along the axis, free space, observability."""

    noise_mm: float = Field(1.5, gt=0.0)
    slide_step_mm: float = Field(2.0, gt=0.0)
    correlation_px: float = Field(49.0, ge=1.0)  # area of the range error correlation (7 x 7 px)
    min_segment_px: int = Field(150, ge=6)
    window_margin_px: int = Field(40, ge=0)
    axial_observable_mm: float = Field(10.0, gt=0.0)
    min_explained: float = Field(0.6, ge=0.0, le=1.0)
    min_protrusion_mm: float = 15.0
    min_elongated_protrusion_mm: float = Field(10.0, ge=0.0, allow_inf_nan=False)  # ... or this when elongated
    model_floor_mm: float = Field(0.3, ge=0.0)
    model_floor_deg: float = Field(0.3, ge=0.0)  # added in quadrature to each axis std (see config.hpp)
    normal_half_window_px: int = Field(4, ge=1, le=50)
    refit_residual: bool = True  # fit again what the fitted bodies leave of a segment (stacks)
    # Fit a detection again without its segment's pixels that its fitted body does not show, when
    # they are 15 % of the segment, keeping the new fit when its RMS is below 0.8 of the old
    # one's (then once more): soil taken into a segment (stereo).
    refit_visible: bool = True
    # A segment that gave no detection, explained for at least half of its valid pixels by a
    # detection's fitted body, is fitted again with that detection's segment as one (the pieces of
    # one body on both sides of an occluder: a stacked shell across the one under it).
    join_pieces: bool = True
    # Line-of-sight free space: drop a detection whose fitted body the camera would have to see
    # through (the observed range more than 20 mm behind the body's rendered surface on more than
    # max(100 px, the pixels where it lies on the observed range)). The fit's own free-space term only
    # sees observed points inside the body, not a body floating in front of what was observed.
    free_space_gate: bool = True
    # The slide's free-space term by lines of sight: a window point costs when its line of sight
    # passes through the model (the camera would have seen the model in front of it); False: only
    # when the point lies inside the model's volume (a body floating over observed soil is free).
    line_of_sight: bool = True
    # The full profile refinement's free space: a window point whose line of sight passes through
    # the refined body by more than 3 noise (as the slide counts it) pulls the body off its line of
    # sight by its penetration. False: the refinement sees the segment's points only (a segment
    # that misses the shell's foot then lets the body sink into the soil it hides).
    # On, each shallow refined start is also tried mirrored in its inclination, and the slide
    # samples the window 4x as densely. Off by default: on, the depth runs improve (random seed 24
    # image 19, nose flipped 149 mm -> 3.1 mm; the random preset's image 26, a miss -> 4.2 mm; seed
    # 24 audit 6 / 2 -> 5 / 1) but seed 24 image 35 goes 7.5 -> 19.2 mm, seed 24 stereo image 21 1.0
    # -> 25.6 mm (a wrong type at 0.50), and bench/calibration.py 200 type 0.985 -> 0.983, NEES
    # position 97.0 -> 97.3 % (outside the 93-97 % band). The first two come from the refinement's
    # free-space rows, the calibration changes from the dense window sample (the C++ MatchConfig
    # docstring has the causes).
    refine_free_space: bool = False
    # A detection whose fitted body has less than this fraction of its silhouette inside the
    # image is not reported: it rests on the little of it in view, and nothing beyond the border
    # can contradict it (no range there). 0 = off.
    min_in_view_fraction: float = Field(0.2, ge=0.0, le=1.0, allow_inf_nan=False)
    # Generalised least squares on the range error's correlation: each type's best fit is refined
    # once more on its segment's inlier pixels, whitened by the window's triangle autocorrelation
    # (window sqrt(correlation_px)) plus a white floor of gls_white_fraction (the covariance stays
    # the white-noise one); only on segments of at most gls_max_px pixels. 0 = off. Off by
    # default: condition 6's axis RMS 3.46 -> 3.03 deg only, 6 wrong types of 24 instead of 4,
    # where bench/axis_crb.py bounds it at 0.93 deg; on condition 4 (~4,700 px, all refined)
    # 0.78 -> 0.92 deg (bound 0.29 deg); bench/calibration.py 200 with gls_max_px = 4000: type
    # 0.985 -> 0.977, NEES position 97.0 -> 96.4 %, position + axis 96.4 -> 95.8 % (see config.hpp).
    gls_max_px: int = Field(0, ge=0)
    gls_white_fraction: float = Field(0.05, gt=0.0, allow_inf_nan=False)
    # A runner-up type with at least this posterior gets candidates of its own, tagged with its
    # obj_id, for the metal finder to settle the type; 1 keeps only the detection's type.
    type_candidate_min: float = Field(0.02, ge=0.0, le=1.0, allow_inf_nan=False)


class Config(_Section):
    """All settings; `Config()` gives the defaults, `Config.from_toml(path)` reads a file."""

    segment: SegmentConfig = Field(default_factory=SegmentConfig)
    axis: AxisConfig = Field(default_factory=AxisConfig)
    stereo: StereoConfig = Field(default_factory=StereoConfig)
    match: MatchConfig = Field(default_factory=MatchConfig)

    @classmethod
    def from_toml(cls, path: str | Path) -> "Config":
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FileFormatError(f"{path}: no such file") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"{path}: invalid TOML: {exc}") from None
        try:
            cfg = cls.model_validate(data)
        except ValidationError as exc:
            problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
            raise FileFormatError(f"{path}: invalid configuration: {problems}") from None
        try:  # the cross-field and finiteness rules live in the C++ validate(): run them now
            cfg.to_native()
        except InvalidInputError as exc:
            raise FileFormatError(f"{path}: invalid configuration: {exc}") from None
        return cfg

    def for_source(self, source: str) -> "Config":
        """The settings for a range image from `source`: "depth" (a depth sensor's or given
        depth: unchanged) or "stereo" (this package's trinocular matcher: the segmentation's
        min_object_height_mm becomes stereo.segment_min_object_height_mm and the match's
        min_elongated_protrusion_mm stereo.match_min_elongated_protrusion_mm, and the area over
        which range errors are correlated, match.correlation_px, is at least the SAD window,
        stereo.block_size squared: each range pixel is the best match of a whole window, so its
        neighbours' errors are not independent, and with 49 px the covariances and type
        posteriors of stereo fits were over-confident), and the segmentation's border_band_px
        grows by the range's invalid frame, half the SAD window plus one (16 -> 24 px: a pit
        wall's foot lies that much further in). A copy; self is kept."""
        if source == "depth":
            return self.model_copy(deep=True)
        if source != "stereo":
            raise InvalidInputError(f"source must be 'depth' or 'stereo', got {source!r}")
        out = self.model_copy(deep=True)
        out.segment.min_object_height_mm = self.stereo.segment_min_object_height_mm
        out.match.min_elongated_protrusion_mm = self.stereo.match_min_elongated_protrusion_mm
        out.match.correlation_px = max(self.match.correlation_px, float(self.stereo.block_size) ** 2)
        # The range's frame of invalid pixels (half the SAD window) moves the image border inward.
        out.segment.border_band_px = self.segment.border_band_px + self.stereo.block_size // 2 + 1
        return out

    def to_toml(self) -> str:
        return tomli_w.dumps(self.model_dump())

    def write_toml(self, path: str | Path, overwrite: bool = False) -> None:
        path = Path(path)
        if path.exists() and not overwrite:
            raise FileExistsError(f"{path}: exists; pass overwrite=True (--force) to replace it")
        path.write_text(self.to_toml(), encoding="utf-8")

    def to_native(self) -> _core.Config:
        """The C++ Config with the same values (validated by the C++ side too)."""
        native = _core.Config()
        for section in type(self).model_fields:
            target = getattr(native, section)
            for key, value in getattr(self, section).model_dump().items():
                setattr(target, key, value)
            setattr(native, section, target)
        native.validate()
        return native
