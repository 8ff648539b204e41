// ROI: rectangle or polygon of the container interior; OpenCV rasterises the polygon.
#include "excavision/roi.hpp"

#include <opencv2/imgproc.hpp>

#include <limits>
#include <string>

#include "excavision/errors.hpp"

namespace excavision {

Roi Roi::from_rectangle(int x, int y, int width, int height) {
  if (width <= 0 || height <= 0)
    throw InvalidInput("roi: rectangle width and height must be > 0, got " + std::to_string(width) + " x " +
                       std::to_string(height));
  Roi r;
  r.kind = Kind::Rectangle;
  r.rectangle = cv::Rect(x, y, width, height);
  return r;
}

Roi Roi::from_polygon(std::vector<cv::Point> vertices) {
  if (vertices.size() < 3)
    throw InvalidInput("roi: a polygon needs at least 3 vertices, got " + std::to_string(vertices.size()));
  Roi r;
  r.kind = Kind::Polygon;
  r.polygon = std::move(vertices);
  return r;
}

cv::Mat roi_mask(cv::Size size, const Roi& roi) {
  if (size.width <= 0 || size.height <= 0) throw InvalidInput("roi: image size must be positive");
  switch (roi.kind) {
    case Roi::Kind::None:
      return cv::Mat(size, CV_8U, cv::Scalar(255));
    case Roi::Kind::Rectangle: {
      if (roi.rectangle.width <= 0 || roi.rectangle.height <= 0)
        throw InvalidInput("roi: rectangle width and height must be > 0");
      const cv::Rect clipped = roi.rectangle & cv::Rect(0, 0, size.width, size.height);
      if (clipped.empty()) throw InvalidInput("roi: the rectangle lies entirely outside the image");
      cv::Mat m(size, CV_8U, cv::Scalar(0));
      m(clipped).setTo(255);
      return m;
    }
    case Roi::Kind::Polygon: {
      if (roi.polygon.size() < 3) throw InvalidInput("roi: a polygon needs at least 3 vertices");
      cv::Mat m(size, CV_8U, cv::Scalar(0));
      const std::vector<std::vector<cv::Point>> polys{roi.polygon};
      cv::fillPoly(m, polys, cv::Scalar(255), cv::LINE_8);
      return m;
    }
  }
  throw InvalidInput("roi: unknown kind");
}

cv::Mat apply_roi(const cv::Mat& depth, const Roi& roi) {
  if (depth.empty() || depth.type() != CV_32FC1)
    throw InvalidInput("apply_roi: depth must be a non-empty CV_32FC1 image");
  cv::Mat out = depth.clone();
  if (roi.kind == Roi::Kind::None) return out;
  out.setTo(std::numeric_limits<float>::quiet_NaN(), roi_mask(depth.size(), roi) == 0);
  return out;
}

}  // namespace excavision
