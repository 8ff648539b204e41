"""
excavision native core (C++17): stages, types and file I/O
"""
from __future__ import annotations
import collections.abc
import numpy
import numpy.typing
import typing
__all__: list[str] = ['AxisConfig', 'BodyOfRevolution', 'Camera', 'Config', 'Conic', 'Cylinder', 'Detection', 'FileFormatError', 'IdentifyResult', 'InvalidInputError', 'MatchConfig', 'MatchOptions', 'NumericalError', 'Observability', 'PaperAxisResult', 'PaperAxisSlice', 'Pose', 'PoseCandidate', 'RectifiedRig', 'Rig', 'SegmentConfig', 'StereoConfig', 'axis_angles', 'axis_from_angles', 'axis_tangent_basis', 'builtin_catalog', 'describe_conic', 'fit_conic', 'fit_cylinder', 'identify_segments', 'io', 'kcr_bound', 'match_multibaseline', 'match_pair', 'paper_axis', 'range_from_rig', 'rectify', 'segment', 'sim', 'subpixel_histogram', 'validate_catalog', 'validate_depth', 'visible_labels']
class InvalidInputError(ValueError):
    pass
class FileFormatError(ValueError):
    pass
class NumericalError(RuntimeError):
    pass
class Camera:
    """
    Pinhole camera (OpenCV convention) with world-to-camera extrinsics, mm
    """
    @staticmethod
    def paper_rig(height_mm: typing.SupportsFloat | typing.SupportsIndex = 700.0) -> Camera:
        ...
    def __getstate__(self) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"], int, int, typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]]:
        ...
    @typing.overload
    def __init__(self, K: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"], width: typing.SupportsInt | typing.SupportsIndex, height: typing.SupportsInt | typing.SupportsIndex, R_w2c: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"] | None = None, t_w2c: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"] | None = None) -> None:
        ...
    @typing.overload
    def __init__(self, K: typing.Any, width: typing.Any, height: typing.Any, R_w2c: typing.Any = None, t_w2c: typing.Any = None) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: tuple) -> None:
        ...
    def backproject(self, u: typing.SupportsFloat | typing.SupportsIndex, v: typing.SupportsFloat | typing.SupportsIndex, z_mm: typing.SupportsFloat | typing.SupportsIndex) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    def camera_to_world(self, p_cam: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    def project(self, p_cam: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"]:
        ...
    def world_to_camera(self, p_world: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def K(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def R_w2c(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def center_world(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def height(self) -> int:
        ...
    @property
    def t_w2c(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def width(self) -> int:
        ...
class Pose:
    """
    Rigid transform model-to-camera (R, t in mm), as in BOP
    """
    @staticmethod
    def from_axis(base: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], axis: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> Pose:
        ...
    def __init__(self, R: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"] = ..., t: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"] = ...) -> None:
        ...
    def __matmul__(self, arg0: Pose) -> Pose:
        ...
    def __repr__(self) -> str:
        ...
    def apply(self, arg0: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    def inverse(self) -> Pose:
        ...
    @property
    def R(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def t(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
class BodyOfRevolution:
    """
    Catalog model: body of revolution r(z), model +z = axis
    """
    def __init__(self, id: typing.SupportsInt | typing.SupportsIndex, name: str, calibre_mm: typing.SupportsFloat | typing.SupportsIndex, profile: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[m, 2]"], alpha_axial_m3: typing.SupportsFloat | typing.SupportsIndex = 0.0, alpha_transverse_m3: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def radius_at(self, z_mm: typing.Annotated[numpy.typing.ArrayLike, numpy.float64]) -> typing.Any:
        ...
    def slope_at(self, z_mm: typing.Annotated[numpy.typing.ArrayLike, numpy.float64]) -> typing.Any:
        ...
    def tessellate(self, segments: typing.SupportsInt | typing.SupportsIndex = 64) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]"], typing.Annotated[numpy.typing.NDArray[numpy.int32], "[m, 3]"]]:
        """
        (vertices (N,3) mm, faces (M,3) int) of the surface mesh
        """
    @property
    def alpha_axial_m3(self) -> float:
        ...
    @property
    def alpha_transverse_m3(self) -> float:
        ...
    @property
    def calibre_mm(self) -> float:
        ...
    @property
    def id(self) -> int:
        ...
    @property
    def length_mm(self) -> float:
        ...
    @property
    def max_radius_mm(self) -> float:
        ...
    @property
    def name(self) -> str:
        ...
    @property
    def profile(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]"]:
        ...
class PoseCandidate:
    @property
    def axis(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def obj_id(self) -> int:
        ...
    @property
    def position_mm(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def weight(self) -> float:
        ...
class Observability:
    @property
    def axial(self) -> bool:
        ...
    @property
    def nose_sign(self) -> bool:
        ...
class Detection:
    """
    One identified object: type, pose, uncertainty, observability
    """
    def __repr__(self) -> str:
        ...
    @property
    def axial_max_mm(self) -> float:
        ...
    @property
    def axial_min_mm(self) -> float:
        ...
    @property
    def axis(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def candidates(self) -> list[PoseCandidate]:
        ...
    @property
    def covariance(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[5, 5]"]:
        ...
    @property
    def name(self) -> str:
        ...
    @property
    def obj_id(self) -> int:
        ...
    @property
    def observable(self) -> Observability:
        ...
    @property
    def pixels(self) -> int:
        ...
    @property
    def pose_m2c(self) -> Pose:
        ...
    @property
    def position_mm(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def rms_mm(self) -> float:
        ...
    @property
    def runner_up_confidence(self) -> float:
        ...
    @property
    def runner_up_obj_id(self) -> int:
        ...
    @property
    def score(self) -> float:
        ...
    @property
    def segment_label(self) -> int:
        ...
    @property
    def type_confidence(self) -> float:
        ...
class SegmentConfig:
    method: str
    seed_rule: str
    def __init__(self) -> None:
        ...
    @property
    def background_height_mm(self) -> float:
        ...
    @background_height_mm.setter
    def background_height_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def border_band_px(self) -> int:
        ...
    @border_band_px.setter
    def border_band_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def connectivity(self) -> int:
        ...
    @connectivity.setter
    def connectivity(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def fill_invalid_px(self) -> int:
        ...
    @fill_invalid_px.setter
    def fill_invalid_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def jump_mm(self) -> float:
        ...
    @jump_mm.setter
    def jump_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def level_step_mm(self) -> float:
        ...
    @level_step_mm.setter
    def level_step_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_area_step_px(self) -> int:
        ...
    @max_area_step_px.setter
    def max_area_step_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_elongated_height_mm(self) -> float:
        ...
    @min_elongated_height_mm.setter
    def min_elongated_height_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_growth_mm(self) -> float:
        ...
    @min_growth_mm.setter
    def min_growth_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_object_height_mm(self) -> float:
        ...
    @min_object_height_mm.setter
    def min_object_height_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_region_area_px(self) -> int:
        ...
    @min_region_area_px.setter
    def min_region_area_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_seed_area_px(self) -> int:
        ...
    @min_seed_area_px.setter
    def min_seed_area_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_seed_height_mm(self) -> float:
        ...
    @min_seed_height_mm.setter
    def min_seed_height_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def nearest_fraction(self) -> float:
        ...
    @nearest_fraction.setter
    def nearest_fraction(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def smoothing_radius_px(self) -> int:
        ...
    @smoothing_radius_px.setter
    def smoothing_radius_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def soil_window_mm(self) -> float:
        ...
    @soil_window_mm.setter
    def soil_window_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def soil_window_px(self) -> int:
        ...
    @soil_window_px.setter
    def soil_window_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class AxisConfig:
    conic_method: str
    method: str
    def __init__(self) -> None:
        ...
    @property
    def slice_half_width_mm(self) -> float:
        ...
    @slice_half_width_mm.setter
    def slice_half_width_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def slice_step_mm(self) -> float:
        ...
    @slice_step_mm.setter
    def slice_step_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class StereoConfig:
    lr_keep_occluded: bool
    prefilter: str
    slanted_follow_slope: bool
    slanted_refinement: bool
    subpixel: str
    support_windows: str
    window_correction: bool
    def __init__(self) -> None:
        ...
    @property
    def block_size(self) -> int:
        ...
    @block_size.setter
    def block_size(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def lr_max_diff(self) -> int:
        ...
    @lr_max_diff.setter
    def lr_max_diff(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def match_min_elongated_protrusion_mm(self) -> float:
        ...
    @match_min_elongated_protrusion_mm.setter
    def match_min_elongated_protrusion_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_depth_mm(self) -> float:
        ...
    @max_depth_mm.setter
    def max_depth_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_depth_mm(self) -> float:
        ...
    @min_depth_mm.setter
    def min_depth_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def prefilter_cap(self) -> int:
        ...
    @prefilter_cap.setter
    def prefilter_cap(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def segment_min_object_height_mm(self) -> float:
        ...
    @segment_min_object_height_mm.setter
    def segment_min_object_height_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def slanted_iterations(self) -> int:
        ...
    @slanted_iterations.setter
    def slanted_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def speckle_range_px(self) -> float:
        ...
    @speckle_range_px.setter
    def speckle_range_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def speckle_window_px(self) -> int:
        ...
    @speckle_window_px.setter
    def speckle_window_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def texture_threshold(self) -> int:
        ...
    @texture_threshold.setter
    def texture_threshold(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def uniqueness_ratio(self) -> int:
        ...
    @uniqueness_ratio.setter
    def uniqueness_ratio(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def window_correction_smoothing_px(self) -> int:
        ...
    @window_correction_smoothing_px.setter
    def window_correction_smoothing_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class MatchConfig:
    free_space_gate: bool
    join_pieces: bool
    line_of_sight: bool
    refine_free_space: bool
    refit_residual: bool
    refit_visible: bool
    def __init__(self) -> None:
        ...
    @property
    def axial_observable_mm(self) -> float:
        ...
    @axial_observable_mm.setter
    def axial_observable_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def correlation_px(self) -> float:
        ...
    @correlation_px.setter
    def correlation_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def gls_max_px(self) -> int:
        ...
    @gls_max_px.setter
    def gls_max_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def gls_white_fraction(self) -> float:
        ...
    @gls_white_fraction.setter
    def gls_white_fraction(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_elongated_protrusion_mm(self) -> float:
        ...
    @min_elongated_protrusion_mm.setter
    def min_elongated_protrusion_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_explained(self) -> float:
        ...
    @min_explained.setter
    def min_explained(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_in_view_fraction(self) -> float:
        ...
    @min_in_view_fraction.setter
    def min_in_view_fraction(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_protrusion_mm(self) -> float:
        ...
    @min_protrusion_mm.setter
    def min_protrusion_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_segment_px(self) -> int:
        ...
    @min_segment_px.setter
    def min_segment_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def model_floor_deg(self) -> float:
        ...
    @model_floor_deg.setter
    def model_floor_deg(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def model_floor_mm(self) -> float:
        ...
    @model_floor_mm.setter
    def model_floor_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def noise_mm(self) -> float:
        ...
    @noise_mm.setter
    def noise_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def normal_half_window_px(self) -> int:
        ...
    @normal_half_window_px.setter
    def normal_half_window_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def slide_step_mm(self) -> float:
        ...
    @slide_step_mm.setter
    def slide_step_mm(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def type_candidate_min(self) -> float:
        ...
    @type_candidate_min.setter
    def type_candidate_min(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def window_margin_px(self) -> int:
        ...
    @window_margin_px.setter
    def window_margin_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class Config:
    axis: AxisConfig
    match: MatchConfig
    segment: SegmentConfig
    stereo: StereoConfig
    def __init__(self) -> None:
        ...
    def validate(self) -> None:
        ...
class Cylinder:
    """
    A fitted cylinder: axis line (point, unit axis), radius, inliers
    """
    def __repr__(self) -> str:
        ...
    @property
    def axis(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def extent_max_mm(self) -> float:
        ...
    @property
    def extent_min_mm(self) -> float:
        ...
    @property
    def inliers(self) -> numpy.typing.NDArray[numpy.int32]:
        ...
    @property
    def iterations(self) -> int:
        ...
    @property
    def point(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def radius(self) -> float:
        ...
    @property
    def rms(self) -> float:
        ...
class IdentifyResult:
    @property
    def detections(self) -> list[Detection]:
        ...
    @property
    def labels(self) -> numpy.typing.NDArray[numpy.int32]:
        ...
    @property
    def notes(self) -> list[str]:
        ...
    @property
    def object_labels(self) -> numpy.typing.NDArray[numpy.int32]:
        ...
    @property
    def stage_ms(self) -> dict[str, float]:
        ...
class MatchOptions:
    """
    Settings of the SAD matcher (see StereoConfig)
    """
    lr_keep_occluded: bool
    prefilter: str
    slanted_follow_slope: bool
    slanted_refinement: bool
    subpixel: str
    support_windows: str
    window_correction: bool
    @staticmethod
    def from_config(stereo_config: StereoConfig) -> MatchOptions:
        ...
    def __init__(self) -> None:
        ...
    def __repr__(self) -> str:
        ...
    @property
    def block_size(self) -> int:
        ...
    @block_size.setter
    def block_size(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def lr_max_diff(self) -> int:
        ...
    @lr_max_diff.setter
    def lr_max_diff(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def prefilter_cap(self) -> int:
        ...
    @prefilter_cap.setter
    def prefilter_cap(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def slanted_iterations(self) -> int:
        ...
    @slanted_iterations.setter
    def slanted_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def speckle_range_px(self) -> float:
        ...
    @speckle_range_px.setter
    def speckle_range_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def speckle_window_px(self) -> int:
        ...
    @speckle_window_px.setter
    def speckle_window_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def texture_threshold(self) -> int:
        ...
    @texture_threshold.setter
    def texture_threshold(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def threads(self) -> int:
        ...
    @threads.setter
    def threads(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def uniqueness_ratio(self) -> int:
        ...
    @uniqueness_ratio.setter
    def uniqueness_ratio(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def window_correction_smoothing_px(self) -> int:
        ...
    @window_correction_smoothing_px.setter
    def window_correction_smoothing_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class Rig:
    """
    2 or 3 cameras: reference, horizontal (+x), vertical (+y)
    """
    @staticmethod
    def from_opencv_file(path: str) -> Rig:
        ...
    def __init__(self, cameras: collections.abc.Sequence[Camera], distortion: collections.abc.Sequence[collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex]] = []) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def baseline(self, k: typing.SupportsInt | typing.SupportsIndex) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        """
        centre of camera k in the reference camera frame (mm)
        """
    def validate(self) -> None:
        ...
    @property
    def cameras(self) -> list[Camera]:
        ...
    @property
    def distortion(self) -> list[list[float]]:
        ...
class RectifiedRig:
    """
    Common rectification of a rig (read-only)
    """
    def __repr__(self) -> str:
        ...
    def apply(self, images: collections.abc.Sequence[numpy.ndarray]) -> list[numpy.ndarray]:
        """
        rectified copies of the raw images
        """
    @property
    def K(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def R_rect_ref(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def aligned(self) -> bool:
        ...
    @property
    def baseline_h_mm(self) -> float:
        ...
    @property
    def baseline_v_mm(self) -> float:
        ...
    @property
    def height(self) -> int:
        ...
    @property
    def width(self) -> int:
        ...
class Conic:
    """
    Fitted conic A x^2 + B xy + C y^2 + D x + E y + F = 0 (unit-norm coeffs, A + C > 0)
    """
    def __repr__(self) -> str:
        ...
    @property
    def angle(self) -> float:
        ...
    @property
    def axes(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"]:
        ...
    @property
    def center(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"]:
        ...
    @property
    def coeffs(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[6, 1]"]:
        ...
    @property
    def converged(self) -> bool:
        ...
    @property
    def covariance(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[6, 6]"]:
        ...
    @property
    def is_ellipse(self) -> bool:
        ...
    @property
    def iterations(self) -> int:
        ...
    @property
    def method(self) -> str:
        ...
    @property
    def num_points(self) -> int:
        ...
    @property
    def sigma(self) -> float:
        ...
    @property
    def type(self) -> str:
        ...
class PaperAxisSlice:
    """
    One slice of the paper's axis method (paper 4.4)
    """
    def __repr__(self) -> str:
        ...
    @property
    def angle(self) -> float:
        ...
    @property
    def center_2d(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"]:
        ...
    @property
    def center_world(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def conic_type(self) -> str:
        ...
    @property
    def converged(self) -> bool:
        ...
    @property
    def is_ellipse(self) -> bool:
        ...
    @property
    def nearest_point(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def num_selected_points(self) -> int:
        ...
    @property
    def num_slab_points(self) -> int:
        ...
    @property
    def position_mm(self) -> float:
        ...
    @property
    def semi_axes(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"]:
        ...
    @property
    def status(self) -> str:
        ...
class PaperAxisResult:
    """
    Paper axis method result: principal axis of the ellipse centres, inertial axis, slices
    """
    def __repr__(self) -> str:
        ...
    @property
    def direction(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def found(self) -> bool:
        ...
    @property
    def inertial_direction(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def inertial_eigenvalues(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def inertial_point(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def num_points(self) -> int:
        ...
    @property
    def num_slices_used(self) -> int:
        ...
    @property
    def plane_u(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def plane_v(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def point(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def reason(self) -> str:
        ...
    @property
    def slices(self) -> list[PaperAxisSlice]:
        ...
def _set_identify_reference(flags: typing.SupportsInt | typing.SupportsIndex) -> None:
    """
    Tests only: identify's reference implementations (bit 1 slide search, bit 2 numeric Jacobian, bit 4 every type refined, bit 8 Eigen's LM in the profile refinement, bit 16 Eigen's LM in fit_cylinder, bit 32 the screening without its slide bound, bit 64 the free-space gate casts again and checks its cast cache); 0 = fast.
    """
def axis_angles(axis_world: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> tuple[float, float]:
    """
    (theta, phi) in radians of a world axis: inclination and heading (paper)
    """
def axis_from_angles(theta: typing.SupportsFloat | typing.SupportsIndex, phi: typing.SupportsFloat | typing.SupportsIndex) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
    ...
def axis_tangent_basis(axis: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]]:
    ...
def builtin_catalog() -> list[BodyOfRevolution]:
    """
    The built-in 75 mm and 90 mm shells
    """
def describe_conic(coeffs: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[6, 1]"]) -> Conic:
    ...
def fit_conic(points_xy: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]", "flags.c_contiguous"], method: str = 'hyper', weights: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 1]"] | None = None, sigma: typing.SupportsFloat | typing.SupportsIndex | None = None, radius: typing.SupportsFloat | typing.SupportsIndex | None = None, max_iterations: typing.SupportsInt | typing.SupportsIndex = 100, tolerance: typing.SupportsFloat | typing.SupportsIndex = 1e-06) -> Conic:
    ...
def fit_cylinder(points_xyz: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]", "flags.c_contiguous"], radius: typing.SupportsFloat | typing.SupportsIndex | None = None, inlier_mm: typing.SupportsFloat | typing.SupportsIndex | None = None, seed: typing.SupportsInt | typing.SupportsIndex = 1) -> Cylinder:
    """
    Robust cylinder fit to (N, 3) points in mm (tolerates >= 50 % outliers); radius given = known-radius fit
    """
def identify_segments(depth_mm: numpy.ndarray, camera: Camera, catalog: collections.abc.Sequence[BodyOfRevolution], config: Config, labels: numpy.ndarray) -> IdentifyResult:
    ...
def kcr_bound(true_coeffs: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[6, 1]"], true_points: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]", "flags.c_contiguous"], sigma: typing.SupportsFloat | typing.SupportsIndex) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[6, 6]"]:
    ...
def match_multibaseline(reference: numpy.ndarray, targets: collections.abc.Sequence[numpy.ndarray], directions: collections.abc.Sequence[str], scales: collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex], min_disparity: typing.SupportsInt | typing.SupportsIndex, num_disparities: typing.SupportsInt | typing.SupportsIndex, options: MatchOptions = ...) -> numpy.typing.NDArray[numpy.float32]:
    ...
def match_pair(left: numpy.ndarray, right: numpy.ndarray, min_disparity: typing.SupportsInt | typing.SupportsIndex, num_disparities: typing.SupportsInt | typing.SupportsIndex, options: MatchOptions = ...) -> numpy.typing.NDArray[numpy.float32]:
    ...
def paper_axis(points_xyz: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]", "flags.c_contiguous"], camera_centre: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], radius_mm: typing.SupportsFloat | typing.SupportsIndex, config: AxisConfig = ...) -> PaperAxisResult:
    ...
def range_from_rig(images: collections.abc.Sequence[numpy.ndarray], rig: Rig, config: StereoConfig, threads: typing.SupportsInt | typing.SupportsIndex = 0) -> tuple[numpy.typing.NDArray[numpy.float32], numpy.typing.NDArray[numpy.bool], numpy.typing.NDArray[numpy.float32]]:
    """
    (depth_mm, valid, disparity) of the reference camera
    """
def rectify(rig: Rig) -> RectifiedRig:
    ...
def subpixel_histogram(disparity: numpy.ndarray, bins: typing.SupportsInt | typing.SupportsIndex = 10) -> list[float]:
    ...
def validate_catalog(models: collections.abc.Sequence[BodyOfRevolution]) -> None:
    ...
def validate_depth(depth_mm: numpy.ndarray) -> None:
    """
    Raise InvalidInputError unless depth is finite > 0 mm or NaN everywhere
    """
def visible_labels(depth_mm: numpy.ndarray, camera: Camera, segments: numpy.ndarray, detections: collections.abc.Sequence[Detection], catalog: collections.abc.Sequence[BodyOfRevolution]) -> tuple[numpy.typing.NDArray[numpy.int32], numpy.typing.NDArray[numpy.float32]]:
    """
    Visible pixels of fitted detections (see Result.object_labels): (labels, model depth mm).
    """
__version__: str = '0.1.0'

class io:
    """Submodule excavision._core.io."""
    @staticmethod
    def read_cloud(path: str) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]"], typing.Any, int, int]:
        """
        (points (N,3) in file units, labels (N,) uint32 or None, width, height)
        """
    @staticmethod
    def read_depth_png(path: str, depth_scale: typing.SupportsFloat | typing.SupportsIndex = 1.0) -> numpy.typing.NDArray[numpy.float32]:
        ...
    @staticmethod
    def read_gray_png(path: str) -> numpy.typing.NDArray[numpy.uint8]:
        ...
    @staticmethod
    def read_scene_camera(path: str) -> dict:
        """
        {im_id: (Camera, depth_scale)}
        """
    @staticmethod
    def write_depth_png(path: str, depth_mm: numpy.ndarray, depth_scale: typing.SupportsFloat | typing.SupportsIndex = 1.0, overwrite: bool = False) -> None:
        ...
    @staticmethod
    def write_gray_png(path: str, image: numpy.ndarray, overwrite: bool = False) -> None:
        ...

class segment:
    """Submodule excavision._core.segment."""
    @staticmethod
    def dynamic_watershed(depth_mm: numpy.ndarray, seeds: typing.Annotated[numpy.typing.ArrayLike, numpy.int32], config: excavision._core.SegmentConfig, tree: bool = False) -> dict:
        ...
    @staticmethod
    def find_seeds(depth_mm: numpy.ndarray, config: excavision._core.SegmentConfig, focal_px: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> dict:
        ...
    @staticmethod
    def regional_minima(image: numpy.ndarray, mask: numpy.ndarray | None = None, connectivity: typing.SupportsInt | typing.SupportsIndex = 1) -> numpy.typing.NDArray[numpy.int32]:
        ...
    @staticmethod
    def roi_mask(height: typing.SupportsInt | typing.SupportsIndex, width: typing.SupportsInt | typing.SupportsIndex, roi: Roi) -> numpy.typing.NDArray[numpy.uint8]:
        ...
    @staticmethod
    def segment(depth_mm: numpy.ndarray, config: excavision._core.SegmentConfig, roi: Roi = ..., focal_px: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> numpy.typing.NDArray[numpy.int32]:
        ...
    @staticmethod
    def watershed(image: numpy.ndarray, markers: numpy.ndarray | None = None, mask: numpy.ndarray | None = None, connectivity: typing.SupportsInt | typing.SupportsIndex = 1, watershed_line: bool = False) -> numpy.typing.NDArray[numpy.int32]:
        ...

class sim:
    """Submodule excavision._core.sim."""
    @staticmethod
    def cast_rays(origins: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[m, 3]"], directions: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[m, 3]"], soil: HeightField | None, models: collections.abc.Sequence[excavision._core.BodyOfRevolution], poses_m2w: collections.abc.Sequence[excavision._core.Pose]) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 1]"], typing.Annotated[numpy.typing.NDArray[numpy.int32], "[m, 1]"]]:
        """
        (t (N,) NaN = miss, label (N,) -1 miss / 0 soil / k body k-1) of the nearest hit of each ray
        """
    @staticmethod
    def fbm_noise(x: typing.Annotated[numpy.typing.ArrayLike, numpy.float64], y: typing.Annotated[numpy.typing.ArrayLike, numpy.float64], z: typing.Annotated[numpy.typing.ArrayLike, numpy.float64], scale_mm: typing.Annotated[numpy.typing.ArrayLike, numpy.float64], octaves: typing.Annotated[numpy.typing.ArrayLike, numpy.int32], seed: typing.Annotated[numpy.typing.ArrayLike, numpy.uint64]) -> typing.Any:
        ...
    @staticmethod
    def render(camera: excavision._core.Camera, soil: HeightField | None, models: collections.abc.Sequence[excavision._core.BodyOfRevolution], poses_m2w: collections.abc.Sequence[excavision._core.Pose], with_geometry: bool = False) -> dict:
        """
        Ray-cast depth (mm, NaN = nothing), labels (0 soil/nothing, k = body k-1) [, points/normals world]
        """
    @staticmethod
    def render_gray(camera: excavision._core.Camera, soil: HeightField | None, models: collections.abc.Sequence[excavision._core.BodyOfRevolution], poses_m2w: collections.abc.Sequence[excavision._core.Pose], shading: ShadingParams) -> numpy.typing.NDArray[numpy.float32]:
        """
        Noise-free grey image (float32, 0..255): procedural texture, Lambertian shading
        """
