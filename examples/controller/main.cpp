// excavision_controller SCENE_DIR IM_ID
// Loads SCENE_DIR/depth/<IM_ID>.png and SCENE_DIR/scene_camera.json (BOP layout, CONTRACT §4)
// and runs what a controller logs before moving: depth checks, back-projection to the world
// (pit) frame, a summary (nearest point, soil level) and the identified shells.
#include <excavision/excavision.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s SCENE_DIR IM_ID\n", argv[0]);
    return 2;
  }
  namespace ev = excavision;
  try {
    const std::string scene = argv[1];
    const int im_id = std::stoi(argv[2]);
    const auto cameras = ev::io::read_scene_camera(scene + "/scene_camera.json");
    const auto it = cameras.find(im_id);
    if (it == cameras.end()) throw ev::InvalidInput("image " + std::to_string(im_id) + " not in scene_camera.json");
    const ev::Camera& cam = it->second.camera;
    char name[16];
    std::snprintf(name, sizeof name, "%06d.png", im_id);
    const cv::Mat depth = ev::io::read_depth_png(scene + "/depth/" + name, it->second.depth_scale);
    if (depth.cols != cam.width || depth.rows != cam.height) throw ev::InvalidInput("depth size != camera size");
    ev::validate_depth(depth);

    std::vector<double> heights;
    Eigen::Vector3d nearest = Eigen::Vector3d::Zero();
    double nearest_z = INFINITY;
    for (int v = 0; v < depth.rows; ++v) {
      for (int u = 0; u < depth.cols; ++u) {
        const float z = depth.at<float>(v, u);
        if (std::isnan(z)) continue;
        const Eigen::Vector3d w = cam.camera_to_world(cam.backproject(u, v, z));
        heights.push_back(w.z());
        if (z < nearest_z) {
          nearest_z = z;
          nearest = w;
        }
      }
    }
    if (heights.empty()) throw ev::InvalidInput("no valid depth pixel");
    std::nth_element(heights.begin(), heights.begin() + heights.size() / 2, heights.end());
    const double soil = heights[heights.size() / 2];
    std::printf("excavision %s\n", ev::version());
    std::printf("image %d: %zu valid pixels of %d\n", im_id, heights.size(), cam.width * cam.height);
    std::printf("median height (soil level) %.1f mm\n", soil);
    std::printf("nearest point to the camera: world (%.1f, %.1f, %.1f) mm, %.1f mm above soil\n", nearest.x(),
                nearest.y(), nearest.z(), nearest.z() - soil);
    for (const auto& m : ev::builtin_catalog())
      std::printf("catalog: %d %s calibre %.0f mm, length %.0f mm\n", m.id, m.name.c_str(), m.calibre_mm,
                  m.length_mm());
    // The whole robust pipeline: segment, then fit every catalog type.
    const ev::IdentifyResult r = ev::identify(depth, cam, ev::builtin_catalog());
    for (const auto& d : r.detections)
      std::printf("detection: %s at world (%.1f, %.1f, %.1f) mm, axis (%.3f, %.3f, %.3f), type confidence %.2f, "
                  "axial %s, nose %s, %zu candidate(s)\n",
                  d.name.c_str(), d.position_mm.x(), d.position_mm.y(), d.position_mm.z(), d.axis.x(), d.axis.y(),
                  d.axis.z(), d.type_confidence, d.observable.axial ? "observable" : "NOT observable",
                  d.observable.nose_sign ? "observable" : "NOT observable", d.candidates.size());
    for (const auto& n : r.notes) std::printf("note: %s\n", n.c_str());
    std::printf("%zu detection(s), %.1f ms\n", r.detections.size(), r.stage_ms.count("total") ? r.stage_ms.at("total") : 0.0);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
