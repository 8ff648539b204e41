// Region of interest: the part of the image inside the container (paper Section 4.3: the
// container walls are excluded before seeding, or their near rims would become seeds).
#pragma once
#include <opencv2/core.hpp>
#include <vector>

namespace excavision {

struct Roi {
  enum class Kind { None, Rectangle, Polygon };
  Kind kind = Kind::None;          ///< None = the whole image (default)
  cv::Rect rectangle;              ///< Kind::Rectangle: pixels kept (x, y, width, height)
  std::vector<cv::Point> polygon;  ///< Kind::Polygon: vertices in pixels; inside and boundary kept

  static Roi whole_image() { return {}; }
  static Roi from_rectangle(int x, int y, int width, int height);
  static Roi from_polygon(std::vector<cv::Point> vertices);
};

/// CV_8U mask of `size`: 255 inside the ROI, 0 in the excluded part. Throws InvalidInput on a
/// non-positive size, an empty rectangle, a rectangle entirely outside the image or a polygon with
/// fewer than 3 vertices. Parts of a rectangle or polygon outside the image are clipped.
cv::Mat roi_mask(cv::Size size, const Roi& roi);

/// A copy of `depth_mm` (CV_32FC1) with NaN outside the ROI.
cv::Mat apply_roi(const cv::Mat& depth_mm, const Roi& roi);

}  // namespace excavision
