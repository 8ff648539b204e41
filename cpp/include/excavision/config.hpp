// Configuration: plain structs with the paper's defaults. python/excavision/config.py mirrors
// them (pydantic) and tests/python/test_config.py checks that both carry the same defaults.
#pragma once
#include <string>

namespace excavision {

struct SegmentConfig {
  std::string method = "markers";    ///< "paper" (dynamic-threshold watershed) | "markers" (default, measured: tests/python/test_segment_sim.py)
  double nearest_fraction = 0.20;    ///< paper 4.3 (1): histogram threshold keeps the nearest 20 %
  int min_seed_area_px = 150;        ///< paper 4.3 (1): labels over 150 px give seeds
  int max_area_step_px = 1300;       ///< paper 4.3 (2): stop when one level adds >= 1300 px
  /// The stop rule is not applied while the water is less than this far below the region's
  /// minimum. 0 = the paper's literal rule. The top band of a long horizontal shell widens by
  /// > 1300 px per mm in its first 2-3 mm at 700 mm (its width grows like sqrt(depth)), and range
  /// noise (Kinect: ~2 mm at 1 m) turns a flat top into a few levels of large steps; either
  /// stops the literal rule on the object itself (tests/cpp/test_segment.cpp, the mOSD clouds in
  /// tests/python/test_segment.py). Cost: an object less than this high above its surroundings
  /// floods into them.
  double min_growth_mm = 5.0;
  double level_step_mm = 1.0;        ///< water level step (the paper's 1 mm range gradation)
  int connectivity = 8;              ///< 4 or 8 neighbourhood
  int smoothing_radius_px = 1;       ///< morphological open/close radius after growing
  int min_region_area_px = 150;      ///< area filter on the final labels
  /// Which pixels give seeds. "nearest_fraction": paper 4.3 (1), the nearest `nearest_fraction`
  /// of the depth histogram; it reaches into the soil when the objects cover less than that
  /// fraction of the view (every soil bump becomes a seed). "soil_height" (default): a soil
  /// surface 1/z = a u + b v + c (exact for a plane seen by a pinhole camera) is fitted by
  /// trimmed least squares from the far half of the valid pixels; seed pixels are those more
  /// than `min_seed_height_mm` in front of it, the growing runs on the depth with that plane
  /// removed, and a final label is kept only if it reaches `min_seed_height_mm` above the soil.
  std::string seed_rule = "soil_height";
  /// "soil_height": seed pixels stand this far above the soil (height smoothed, Gaussian sigma 3 px).
  double min_seed_height_mm = 6.0;
  // The fields below act with seed_rule "soil_height" only (the paper's rule is left as it is).
  /// Local soil: the plane's residual relief (mounds, a pit wall) is followed by an opening with a
  /// disc of this diameter (wider than any object, narrower than a mound or a wall), refined by
  /// the mean of the soil pixels around; 0 = the plane alone. In pixels: 100 suits the paper
  /// rig's shells (55-66 px wide at 700 mm); wider objects in the image need a wider window (the
  /// mOSD Kinect table views, objects up to ~150 px: 200). Parts of the image with no measured
  /// soil within the window (a stereo range's unseen corner, a Kinect's shadows) take the nearest
  /// measured part's soil.
  int soil_window_px = 100;
  /// The same window in millimetres at the soil's distance, used instead of soil_window_px when
  /// the camera's focal length is known (identify; segment() given focal_px > 0): pixels =
  /// round(soil_window_mm * fx / zref), zref the fitted soil plane's depth at the image centre.
  /// 0 = always soil_window_px. The default 136.3 mm is 100 px at the paper rig (fx 513.5 px,
  /// soil at 700 mm). It follows the camera's distance, not the objects' size: the mOSD Kinect
  /// table views (objects up to ~280 mm wide, fx 525 px, table at 1000 mm) need about 380 mm.
  double soil_window_mm = 136.3;
  /// Background (soil) marker: pixels whose height (smoothed, sigma 1.5 px) is below this.
  double background_height_mm = 3.5;
  /// A label is kept only if it reaches this height somewhere (smoothed, sigma 3 px): soil clods
  /// (measured on the simulator: at most 14.4 mm) are dropped, the shells (at least 20.1 mm,
  /// the 70 %-exposed and 20 %-exposed upright ones) kept (bench/bench_segment_sim.py).
  double min_object_height_mm = 16.0;
  /// ... or this height when it is shell-shaped: elongated (see is_elongated in segment.hpp),
  /// as a partly buried shell is and a clod or a bump is not; 0 = no exception.
  double min_elongated_height_mm = 10.0;
  /// Seed pixels next to a depth step larger than this are not seeds, so that objects resting on
  /// one another (stacks) get a seed each; 0 = off.
  double jump_mm = 8.0;
  /// Invalid (NaN) pixels within this distance of a labelled pixel take the label of their nearest
  /// valid pixel (silhouette dropouts belong to the object's visible mask); 0 = never label NaN.
  int fill_invalid_px = 3;
  /// A label that lies wholly within this many pixels of the image border is dropped: what rises
  /// there alone is a container or pit wall that the local soil could not follow (its foot), not
  /// an object (an object in view reaches further in); 0 = keep.
  int border_band_px = 16;
};

struct AxisConfig {
  std::string method = "robust";     ///< "robust" (default) | "paper"
  double slice_step_mm = 8.0;        ///< paper 4.4: planes every 8 mm along the inertial axis
  double slice_half_width_mm = 2.0;  ///< slab half-width around each slicing plane
  std::string conic_method = "renormalization";  ///< paper 4.4 / [6]
};

struct StereoConfig {
  int block_size = 15;               ///< paper 4.1: SAD 15 x 15
  /// Disparity range from a depth range. 330: the camera is 700 mm above the soil and the longest
  /// catalog body standing fully exposed (335 mm) reaches ~365 mm; 400 cut such tops off (random
  /// seed 24 image 21 missed on stereo). See python/excavision/config.py for the numbers.
  double min_depth_mm = 330.0;
  double max_depth_mm = 900.0;
  std::string subpixel = "equiangular";  ///< "equiangular" (no pixel-locking) | "parabola" | "none"
  std::string prefilter = "sobel";   ///< derivative along each baseline, clipped (StereoBM XSOBEL) | "none"
  int prefilter_cap = 31;            ///< clip of that derivative (StereoBM preFilterCap)
  int texture_threshold = 10;        ///< min window sum of |derivative| (StereoBM textureThreshold)
  int uniqueness_ratio = 11;         ///< percent margin of the best over the second best (StereoBM)
  int lr_max_diff = 1;               ///< reference-back consistency along the horizontal pair, px; -1 off
  bool lr_keep_occluded = true;      ///< trinocular: keep pixels that check finds occluded in the horizontal view
  int speckle_window_px = 100;       ///< speckle filter region size (cv::filterSpeckles); 0 off
  double speckle_range_px = 2.0;     ///< max disparity step inside one region
  bool window_correction = true;     ///< remove the window-average (curvature) bias: d += B d - B B d
  int window_correction_smoothing_px = 7;  ///< ... and average the result over this window (odd; 1 = none), bias-free
  bool slanted_refinement = true;    ///< slanted-plane (PatchMatch) refinement near discontinuities and holes
  int slanted_iterations = 3;        ///< ... its propagation sweeps (>= 1)
  bool slanted_follow_slope = false; ///< ... its hole fill follows the plane's slope (MatchOptions)
  /// second SAD pass near discontinuities and holes: "centred" (none) | "shiftable" | "multiple" (MatchOptions)
  std::string support_windows = "centred";
  /// segment.min_object_height_mm for range images of this matcher (identify --source stereo):
  /// the SAD window rounds small peaks off, a 75 mm nose tip 20 % out of the soil smooths to
  /// 16-19 mm where exact depth gives 28-31 mm (soil clods: at most 14.4 mm on exact depth).
  double segment_min_object_height_mm = 13.0;
  /// match.min_elongated_protrusion_mm for this matcher's range images: the window rounds a low
  /// strip off too (the lower shell of a stack, paper condition 9: 13 mm on exact depth, 9.6 mm
  /// on the stereo range).
  double match_min_elongated_protrusion_mm = 8.0;
};

struct MatchConfig {
  double noise_mm = 1.5;             ///< range noise the residuals are scaled by
  double slide_step_mm = 2.0;        ///< coarse step of the slide along the axis (refined to 1/8)
  double correlation_px = 49.0;      ///< pixels per independent residual: the area of the range
                                     ///< error's correlation (7 x 7 for the simulator's stereo-like noise)
  int min_segment_px = 150;          ///< smaller segments are reported, not fitted
  int window_margin_px = 40;         ///< free-space window around a segment
  double axial_observable_mm = 10.0; ///< an admissible slide wider than this = not observable
  double min_explained = 0.6;        ///< fraction of a segment's points the model must explain
  double min_protrusion_mm = 15.0;   ///< a segment must stand this far out of its surroundings
  /// A runner-up type with at least this posterior gets its own candidates (for the metal finder
  /// to settle the type); 1 = only the detection's type.
  double type_candidate_min = 0.02;
  double min_elongated_protrusion_mm = 10.0;  ///< ... or this far when elongated (is_elongated); 0 = off
  double model_floor_mm = 0.3;       ///< model-error floor added to each position std (mm)
  /// Model-error floor added in quadrature to each axis std (degrees). Over random scenes 0-199
  /// (true labels, stereo-like noise) the fit's own axis variance alone is right at the median
  /// (axis NEES median 1.34, chi2(2) 1.39) but has tails (90.5 % inside the 95 % ellipse); 1.0
  /// made it 40x too wide at the median (5-dof 98.3 % inside); 0.3: 96.4 % (5 dof), 98.9 % (axis).
  double model_floor_deg = 0.3;
  int normal_half_window_px = 4;     ///< surface normals from differences over +-this many px
  bool refit_residual = true;        ///< fit again what the fitted bodies leave of a segment (stacks)
  /// Fit a detection again without its segment's pixels that its fitted body does not show, when
  /// they are 15 % of the segment, keeping the new fit when its RMS is below 0.8 of the old
  /// one's (then once more): soil taken into a segment (stereo).
  bool refit_visible = true;
  /// A segment that gave no detection and whose valid pixels a detection's fitted body explains
  /// for at least half (visible there and on the observed range) is fitted again with that
  /// detection's segment as one: the pieces of one body on both sides of an occluder (a stacked
  /// shell across the middle of the one under it).
  bool join_pieces = true;
  /// Line-of-sight free space: drop a detection whose fitted body the camera would have to see
  /// through, i.e. where the observed range lies more than 20 mm behind the body's rendered
  /// surface on more than max(100 px, the pixels where it lies on the observed surface).
  bool free_space_gate = true;
  /// The slide's free-space term by lines of sight: a window point costs when its line of sight,
  /// from the camera to it, passes through the model (the camera would have seen the model in
  /// front of it); false: only when the point lies inside the model's volume (a model floating in
  /// front of observed soil then costs nothing).
  bool line_of_sight = true;
  /// The full profile refinement's free space: a window point whose line of sight passes through
  /// the refined body by more than 3 noise (as the slide counts it) pulls the body off its line of
  /// sight by its penetration; false: the refinement sees the segment's points only (a segment
  /// that misses the shell's foot then lets the body sink into the soil it hides).
  /// On, finish_type also tries each shallow refined start mirrored in its inclination, and the
  /// slide samples the window 4x as densely (identify.cpp: kMirrorMaxDeg, kFineWindowPointsFreeSpace).
  /// Off by default: on, the depth runs improve (random seed 24 image 19, nose flipped 149 mm ->
  /// 3.1 mm; random preset image 26, a miss -> 4.2 mm; seed 24 audit 6 / 2 -> 5 / 1) but seed 24
  /// image 35 goes 7.5 -> 19.2 mm, seed 24 stereo image 21 (a standing shell) 1.0 mm -> a wrong
  /// type at 0.50 and 25.6 mm, and bench/calibration.py 200 type 0.985 -> 0.983, NEES position 97.0
  /// -> 97.3 % (outside the 93-97 % band). Causes, by switching the three parts off one at a time
  /// (session 11): image 35 and stereo image 21 come from the refinement's free-space rows (the
  /// mirrors and the dense sample do not matter there). On image 35 every refinement leaves the
  /// truth, even when started on it (18 deg off without the rows, 10 deg with them; the slide cost
  /// rises from 6,724 to 10,966 / 7,348): its Cauchy loss is pulled by segment pixels that the
  /// slide caps; the rows only make the wrong start win (slide cost 9,304 against 10,209 for a
  /// start 12 deg off), and that fit explains enough of the segment that refit_visible no longer
  /// runs. On stereo image 21 the rows, unbounded where segment residuals are bounded, push one
  /// piece's fit off its segment, so the two pieces of the shell no longer interpenetrate and are
  /// not merged. The calibration changes (seeds 42 and 52 wrong, 173 right, seed 43 7.5 mm at NEES5
  /// 21) come from the dense window sample alone: those near-horizontal types (confidence 0.5-0.75)
  /// and seed 43's slide observability flip with the sample size (1,200 / 2,400 / 4,800 / 9,600 /
  /// all points).
  bool refine_free_space = false;
  /// A detection whose fitted body has less than this fraction of its silhouette inside the
  /// image is not reported (nothing beyond the border can contradict it); 0 = off.
  double min_in_view_fraction = 0.2;
  /// Generalised least squares on the range error's correlation (identify.cpp gls_refine): each
  /// type's best fit is refined once more on all its segment's inlier pixels, whitened by the
  /// window's triangle autocorrelation (window sqrt(correlation_px)) plus a white floor of
  /// gls_white_fraction; the covariance stays the white-noise one. Only on segments of at most
  /// this many pixels (the cost grows with them; the gain is on small segments). 0 = off.
  /// Off by default: bench/axis_crb.py puts the bound on an upright nose (paper condition 6) at
  /// 0.93 deg RMS against 2.56 deg for a fit weighted as white, but this refinement from the
  /// white fit's pose only took condition 6's axis RMS 3.46 -> 3.03 deg (24 detections), with 6
  /// wrong types instead of 4 (the GLS cost is not convex over the start's 3-7 deg error).
  int gls_max_px = 0;
  double gls_white_fraction = 0.05;  ///< the white floor, x the correlated variance (> 0)
};

struct Config {
  SegmentConfig segment;
  AxisConfig axis;
  StereoConfig stereo;
  MatchConfig match;
  /// Throws InvalidInput naming the field when a value is out of range or unknown.
  void validate() const;
};

}  // namespace excavision
