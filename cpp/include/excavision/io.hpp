// File I/O the C++ side needs itself: depth PNG16, 8-bit images, BOP scene_camera.json, PCD/PLY
// clouds. Python's excavision.io builds the BOP dataset reader/writer on top of these.
#pragma once
#include <map>
#include <string>

#include <opencv2/core.hpp>

#include "excavision/camera.hpp"
#include "excavision/types.hpp"

namespace excavision::io {

/// uint16 PNG -> float depth (mm) = value * depth_scale, 0 -> NaN. Throws FileFormatError on a
/// missing, truncated or non-16-bit file.
cv::Mat read_depth_png(const std::string& path, double depth_scale = 1.0);
/// float depth (mm, NaN invalid) -> uint16 PNG with value = round(depth / depth_scale).
/// Throws InvalidInput when a depth does not fit in 16 bits at that scale,
/// FileExistsError when the file exists and overwrite is false.
void write_depth_png(const std::string& path, const cv::Mat& depth_mm, double depth_scale = 1.0,
                     bool overwrite = false);
/// 8-bit grey image (CV_8UC1). Throws FileFormatError when unreadable, truncated or not grey.
cv::Mat read_gray_png(const std::string& path);
void write_gray_png(const std::string& path, const cv::Mat& gray, bool overwrite = false);

struct SceneCamera {
  Camera camera;
  double depth_scale = 1.0;
};
/// BOP scene_camera.json (CONTRACT §4): im_id -> camera. Throws FileFormatError naming the file,
/// the image id and the field when it is malformed.
std::map<int, SceneCamera> read_scene_camera(const std::string& path);

/// PCD (via PCL; x y z and an optional label field) or PLY (vertex x y z [label]).
LabeledCloud read_cloud(const std::string& path);

}  // namespace excavision::io
