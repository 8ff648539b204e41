// ev.segment's C++ call on a stored 640 x 480 float32 depth (raw, mm, NaN invalid): median CPU time
// of this thread, and a fixed call count for callgrind
// (valgrind --tool=callgrind --toggle-collect='excavision::segment*' bench_segment ...).
//
//   bench_segment DEPTH.f32 ROWS COLS METHOD SEED_RULE NEAREST_FRACTION SOIL_WINDOW_PX [REPEAT]
//
// METHOD paper|markers, SEED_RULE nearest_fraction|soil_height. Prints the median ms and a label
// checksum (so that a change that alters labels shows).
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "bench_common.hpp"
#include "excavision/dynamic_watershed.hpp"
#include "excavision/seeds.hpp"
#include "excavision/segment.hpp"

int main(int argc, char** argv) {
  if (argc < 8) {
    std::fprintf(stderr, "usage: %s DEPTH.f32 ROWS COLS METHOD SEED_RULE NEAREST_FRACTION SOIL_WINDOW_PX [REPEAT]\n",
                 argv[0]);
    return 2;
  }
  const cv::Mat depth = read_raw(argv[1], std::atoi(argv[2]), std::atoi(argv[3]), CV_32F);
  excavision::SegmentConfig cfg;
  cfg.method = argv[4];
  cfg.seed_rule = argv[5];
  cfg.nearest_fraction = std::atof(argv[6]);
  cfg.soil_window_px = std::atoi(argv[7]);
  const int repeat = argc > 8 ? std::atoi(argv[8]) : 20;
  cv::Mat labels = excavision::segment(depth, cfg);  // warm-up (per-thread buffers)
  std::vector<double> ms;
  for (int i = 0; i < repeat; ++i) {
    const double t = cpu_ms();
    labels = excavision::segment(depth, cfg);
    ms.push_back(cpu_ms() - t);
  }
  std::sort(ms.begin(), ms.end());
  if (cfg.method == "paper" && cfg.seed_rule == "nearest_fraction") {
    // The paper pipeline's two stages on their own (segment = validation + these two).
    // (segment() takes the points from find_seed_points; find_seeds makes every product.)
    std::vector<double> t_seeds, t_points, t_flood;
    excavision::SeedWorkspace ws;
    cv::Mat grown;
    for (int i = 0; i <= repeat; ++i) {
      const double t0 = cpu_ms();
      const excavision::SeedResult s = excavision::find_seeds(depth, cfg, &ws);
      const double t1 = cpu_ms();
      const std::vector<cv::Point> points = excavision::find_seed_points(depth, cfg);
      const double t2 = cpu_ms();
      excavision::dynamic_watershed(depth, points, cfg, &grown);
      const double t3 = cpu_ms();
      if (points != s.seeds) {
        std::fprintf(stderr, "find_seed_points differs from find_seeds\n");
        return 1;
      }
      if (i == 0) continue;
      t_seeds.push_back(t1 - t0);
      t_points.push_back(t2 - t1);
      t_flood.push_back(t3 - t2);
    }
    auto median = [](std::vector<double>& v) {
      std::sort(v.begin(), v.end());
      return v[v.size() / 2];
    };
    std::printf("find_seeds median %.3f ms, find_seed_points median %.3f ms, dynamic_watershed median %.3f ms\n",
                median(t_seeds), median(t_points), median(t_flood));
  }
  uint64_t sum = 0;
  for (int y = 0; y < labels.rows; ++y)
    for (int x = 0; x < labels.cols; ++x) sum = sum * 1000003u + static_cast<uint32_t>(labels.at<int32_t>(y, x));
  double kmax = 0;
  cv::minMaxLoc(labels, nullptr, &kmax);
  std::printf("median %.3f ms  min %.3f ms  labels %d  checksum %016llx\n", ms[ms.size() / 2], ms[0],
              static_cast<int>(kmax), static_cast<unsigned long long>(sum));
  return 0;
}
