// Identify (issue 6, robust method): segments of a range image -> type, pose, covariance,
// observability and the candidate poses of the hidden part.
#pragma once
#include <map>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "excavision/body_of_revolution.hpp"
#include "excavision/camera.hpp"
#include "excavision/config.hpp"
#include "excavision/roi.hpp"
#include "excavision/types.hpp"

namespace excavision {

struct IdentifyResult {
  std::vector<Detection> detections;
  cv::Mat labels;                          ///< CV_32SC1 segments (0 = background) the fits used
  /// CV_32SC1: k = detections[k-1]'s visible pixels (its fitted body in front of the soil and
  /// not occluded; see visible.hpp), 0 = no detection's.
  cv::Mat object_labels;
  std::map<std::string, double> stage_ms;  ///< per-stage wall time
  std::vector<std::string> notes;          ///< segments not fitted and why
};

/// World tangent basis of a unit axis, shared with the metal finder: e1 = z x u (horizontal,
/// heading-like), e2 = u x e1 (inclination-like); e1 = x when u is vertical.
void axis_tangent_basis(const Eigen::Vector3d& u, Eigen::Vector3d& e1, Eigen::Vector3d& e2);

/// Fit every catalog type to every labelled segment of `depth_mm` (CV_32FC1 mm, NaN invalid) and
/// keep the best type per segment. `labels` is CV_32SC1 of the depth's size (0 = background).
/// Throws InvalidInput on bad depth, camera/size mismatch, an empty catalog or bad labels.
/// Leaves object_labels empty (identify_segments fills it).
/// `partial` (optional): fits that explain at least half of match.min_explained of their
/// segment but less than all of it go there with the note that rejects them, instead of
/// being dropped (identify_segments accepts them when a second fit explains the rest).
struct PartialFit {
  Detection detection;
  std::string note;
};
IdentifyResult fit_segments(const cv::Mat& depth_mm, const Camera& camera, const std::vector<BodyOfRevolution>& catalog,
                            const Config& config, const cv::Mat& labels, std::vector<PartialFit>* partial = nullptr);

/// fit_segments, then (config.match.refit_residual) fit_segments again on the parts of the
/// fitted segments that no fitted body explains (a segment over a stack of shells), then the
/// visible pixels of every detection (object_labels). A first fit that explains too little of
/// its segment (match.min_explained) is kept when the second fit finds another body in the
/// rest and the two together explain match.min_explained of the segment's pixels. `labels` of the result = the input labels
/// with those parts relabelled (new labels above the input's maximum), so that every
/// detection's segment_label names its pixels (the first fit's `pixels` stays the count of the
/// whole segment it was fitted to). Then (config.match.refit_visible) a detection whose body
/// does not show 15 % of its segment's pixels is fitted again without them (soil taken into the
/// segment), and the new fit kept when its RMS is below 0.8 of the old one's. Last
/// (config.match.free_space_gate), a detection is dropped, with a note, when the observed range
/// lies more than 20 mm behind its body's rendered surface on more than max(100 px, the pixels
/// where the body lies on the observed surface): the camera would have seen it;
/// and when less than config.match.min_in_view_fraction of its body's silhouette lies inside
/// the image (nothing beyond the border can contradict it).
IdentifyResult identify_segments(const cv::Mat& depth_mm, const Camera& camera,
                                 const std::vector<BodyOfRevolution>& catalog, const Config& config,
                                 const cv::Mat& labels);

/// The whole robust pipeline on a range image: segment (config.segment) then identify_segments.
/// `roi` (default: the whole image) keeps only that part, e.g. to exclude the container's walls:
/// pixels outside it are unmeasured (NaN) for segmentation and for every fit.
IdentifyResult identify(const cv::Mat& depth_mm, const Camera& camera, const std::vector<BodyOfRevolution>& catalog,
                        const Config& config = Config(), const Roi& roi = Roi());

namespace detail {
/// Tests only (this thread): run identify's reference implementations instead of the fast ones,
/// to check that both agree. Bit 1: the slide search without early rejection, hint ordering or
/// the two-ended interval scan (same result exactly); bit 2: the profile refinement with forward
/// differences instead of the analytic Jacobian (same within the LM tolerance); bit 4: every
/// catalog type refined in full, none left at its screening (the same pose; the posterior and
/// covariance the same to ~1e-9); bit 8: the profile refinement with Eigen's LevenbergMarquardt
/// (QR of the m x 5 Jacobian) instead of small_lm's normal equations (the same algorithm: the
/// same pose up to rounding amplified by the following stages); bit 16: fit_cylinder's
/// refinement with Eigen's LevenbergMarquardt (detail::set_cylinder_fit_reference); bit 32: the
/// type screening slides every start again, without its lower bound (the same result exactly);
/// bit 64: the free-space gate casts every ray again where the visible labelling cast it already,
/// and throws std::logic_error if a cached cast differs (it must not: the same body and pose).
/// 0 = fast.
void set_identify_reference(int flags);
/// The flags of set_identify_reference (this thread).
int identify_reference_flags();
/// Labels are ids, not counts: when the largest label exceeds the pixel count (per-label tables
/// would not fit), `compact` gets them renumbered 1..K in increasing order and `ids[k - 1]` the
/// original of k; returns false (nothing done) otherwise. Throws InvalidInput on a negative label.
bool compact_labels(const cv::Mat& labels, cv::Mat& compact, std::vector<int>& ids);
/// Back to the original ids after a fit on compact labels: each detection's segment_label, the
/// "segment k:" of each note and r.labels (labels above K, parts relabelled by
/// identify_segments, go above the largest original id, or to unused ids when int32 ends).
void restore_label_ids(IdentifyResult& r, const std::vector<int>& ids, const cv::Mat& labels);
}  // namespace detail

}  // namespace excavision
