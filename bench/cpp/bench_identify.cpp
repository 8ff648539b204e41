// identify_segments on a stored range image, for profiling (callgrind) and CPU timing without the
// Python layer. Input written by `python bench/bench_identify.py --dump DIR`: DIR/depth.f32 (H x W
// float32 mm, NaN invalid), DIR/labels.i32 (H x W int32) and DIR/camera.txt ("W H", K 9, R_w2c 9,
// t_w2c 3). Prints this thread's CPU time per call (best and mean of REPEAT) and the stage times.
//   build/cpp/bench/cpp/bench_identify DIR [REPEAT]
#include <time.h>

#include <cstdio>
#include <fstream>
#include <string>

#include "bench_common.hpp"
#include "excavision/excavision.hpp"

namespace ev = excavision;

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s DIR [REPEAT]\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  const int repeat = argc > 2 ? std::stoi(argv[2]) : 10;
  const ev::Camera cam = read_camera_txt(dir);
  const int W = cam.width, H = cam.height;
  const cv::Mat depth = read_raw(dir + "/depth.f32", H, W, CV_32FC1);
  const cv::Mat labels = read_raw(dir + "/labels.i32", H, W, CV_32SC1);
  ev::Config cfg;
  cfg.match.min_protrusion_mm = 5.0;  // true labels, as bench/_calib.py
  double best = 1e30, sum = 0.0;
  ev::IdentifyResult r;
  for (int k = 0; k < repeat; ++k) {
    const double c0 = cpu_ms();
    r = ev::identify_segments(depth, cam, ev::builtin_catalog(), cfg, labels);
    const double dt = cpu_ms() - c0;
    best = std::min(best, dt);
    sum += dt;
  }
  std::printf("identify_segments: %zu detections, CPU %.2f ms best, %.2f ms mean of %d\n", r.detections.size(), best,
              sum / repeat, repeat);
  for (const auto& [k, v] : r.stage_ms) std::printf("  %-14s %8.2f ms (wall, last call)\n", k.c_str(), v);
  for (const auto& d : r.detections)
    std::printf("  obj %d at (%.3f, %.3f, %.3f) axis (%.5f, %.5f, %.5f) conf %.4f\n", d.obj_id, d.position_mm.x(),
                d.position_mm.y(), d.position_mm.z(), d.axis.x(), d.axis.y(), d.axis.z(), d.type_confidence);
  return 0;
}
