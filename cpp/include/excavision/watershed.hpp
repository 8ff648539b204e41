// Marker-based immersion watershed (Vincent & Soille 1991, reference [5] of the paper) with the
// semantics of scikit-image's `segmentation.watershed`, so that the two can be compared pixel
// for pixel: int labels, 0 = unlabelled, markers or (by default) the regional minima, 4- or
// 8-connectivity, a mask, optional one-pixel watershed lines, float and integer images.
#pragma once
#include <opencv2/core.hpp>

namespace excavision {

/// Flood `image` from `markers`.
///
/// - `image`: single channel, any of CV_8U/8S/16U/16S/32S/32F/64F; values inside the mask must be
///   finite. It is read as float64 (as scikit-image does).
/// - `markers`: CV_32S of the same size, non-zero = marker label; empty = the regional minima of
///   `image` (plateaus strictly lower than all their neighbours, computed on the whole image and
///   then restricted to the mask), labelled 1..K in raster order.
/// - `mask`: CV_8U of the same size, non-zero = pixel may be labelled; empty = every pixel.
/// - `connectivity`: 1 (4-neighbourhood) or 2 (8-neighbourhood).
/// - `watershed_line`: pixels that touch two different labels when they are reached stay 0.
///
/// Returns CV_32S labels. Ties (plateaus) are settled by the time of entry into the queue, which
/// splits a plateau by geodesic distance to the competing markers and is fully deterministic.
/// Throws InvalidInput on a bad type, size, connectivity or a non-finite value inside the mask.
cv::Mat watershed(const cv::Mat& image, const cv::Mat& markers = cv::Mat(), const cv::Mat& mask = cv::Mat(),
                  int connectivity = 1, bool watershed_line = false);

/// The same immersion with one hierarchical (bucket) queue, Vincent & Soille 1991 proper: `relief`
/// CV_32F (NaN = never labelled) quantised to `step` (levels floor((v - min) / step)), one FIFO
/// per level, so a plateau is split by geodesic distance. Only the marker pixels that touch an
/// unlabelled valid pixel enter the queue, and each other pixel enters once: O(N + levels), no
/// heap. `markers` CV_32S (0 = to be flooded); `connectivity` 4 or 8. Equal to `watershed`
/// (no line) wherever the quantisation breaks no order and marker ties are not involved (tested
/// against scikit-image). Throws InvalidInput on bad types, a step <= 0 or > 2^24 levels.
cv::Mat flood_levels(const cv::Mat& relief, const cv::Mat& markers, double step, int connectivity);
/// flood_levels into `labels` itself (continuous CV_32SC1, the markers on entry): no copy.
void flood_levels_in_place(const cv::Mat& relief, cv::Mat& labels, double step, int connectivity);

/// The default markers of `watershed`: regional minima of `image` restricted to `mask`, labelled
/// 1..K in raster order of their first pixel (scikit-image `local_minima` + `label`). CV_32S.
cv::Mat regional_minima_markers(const cv::Mat& image, const cv::Mat& mask = cv::Mat(), int connectivity = 1);

}  // namespace excavision
