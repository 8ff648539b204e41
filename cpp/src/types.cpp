#include "excavision/types.hpp"

#include <cmath>
#include <limits>
#include <sstream>

#include "excavision/errors.hpp"

namespace excavision {

void validate_depth(const cv::Mat& depth) {
  if (depth.empty()) throw InvalidInput("depth image is empty");
  if (depth.type() != CV_32FC1) throw InvalidInput("depth image must be single-channel float32 (mm, NaN invalid)");
  for (int v = 0; v < depth.rows; ++v) {
    const float* row = depth.ptr<float>(v);
    // A branch-free test of the row first (vectorised), the message's search only when it fails.
    bool bad = false;
    for (int u = 0; u < depth.cols; ++u) {
      const float z = row[u];
      bad |= (z == z) & !(z > 0.0f && z <= std::numeric_limits<float>::max());
    }
    if (!bad) continue;
    for (int u = 0; u < depth.cols; ++u) {
      const float z = row[u];
      if (std::isnan(z)) continue;
      if (!std::isfinite(z) || z <= 0.0f) {
        std::ostringstream s;
        s << "depth image has an invalid value " << z << " at (u=" << u << ", v=" << v
          << "); use NaN for missing depth, values must be finite and > 0 mm";
        throw InvalidInput(s.str());
      }
    }
  }
}

}  // namespace excavision
