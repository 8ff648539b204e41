// Axis + matching per object (identify_segments on that object's segment alone) vs PCL normals +
// SACSegmentationFromNormals (cylinder) on the same points: the segment's valid pixels
// back-projected to the world frame (issue 6 acceptance: >= 10x faster, smaller axis error).
// Input: the directories `python bench/bench_identify.py --dump DIR` writes (depth.f32,
// labels.i32, camera.txt, truth.txt: per label its true axis). Per object: this thread's CPU
// time, best of REPEAT, of each method, the ratio PCL / ours, and both axis errors against the
// truth. Ours includes the back-projection, the type identification, the covariance and the
// visible-pixel stage; PCL gets the points ready-made. One thread. Asserts nothing.
//   build/cpp/bench/cpp/bench_axis_pcl DIR... [--repeat N]
#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <pcl/point_types.h>

#include "bench_common.hpp"
#include "excavision/excavision.hpp"
#include "pcl_baseline.hpp"

namespace ev = excavision;

static double angle_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::min(1.0, std::abs(a.normalized().dot(b.normalized())))) * 180.0 / M_PI;
}

int main(int argc, char** argv) {
  std::vector<std::string> dirs;
  int repeat = 5;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--repeat") && i + 1 < argc) repeat = std::stoi(argv[++i]);
    else dirs.push_back(argv[i]);
  }
  if (dirs.empty()) {
    std::fprintf(stderr, "usage: %s DIR... [--repeat N]\n", argv[0]);
    return 2;
  }
  const std::vector<ev::BodyOfRevolution> catalog = ev::builtin_catalog();
  double r_lo = INFINITY, r_hi = 0.0;
  for (const auto& m : catalog) {
    r_lo = std::min(r_lo, m.max_radius_mm());
    r_hi = std::max(r_hi, m.max_radius_mm());
  }
  ev::Config cfg;
  cfg.match.min_protrusion_mm = 5.0;  // true labels, as bench/_calib.py
  std::printf("%-28s %6s %9s %9s %7s %10s %10s\n", "scene / label", "points", "ours ms", "PCL ms", "PCL/us",
              "ours deg", "PCL deg");
  double sum_ours = 0, sum_pcl = 0, sum_eo = 0, sum_ep = 0;
  int n_obj = 0;
  for (const auto& dir : dirs) {
    const ev::Camera cam = read_camera_txt(dir);
    const int W = cam.width, H = cam.height;
    std::map<int, Eigen::Vector3d> truth;
    std::ifstream tf(dir + "/truth.txt");
    for (int l; tf >> l;) {
      Eigen::Vector3d a;
      tf >> a[0] >> a[1] >> a[2];
      truth[l] = a;
    }
    const cv::Mat depth = read_raw(dir + "/depth.f32", H, W, CV_32FC1);
    const cv::Mat labels = read_raw(dir + "/labels.i32", H, W, CV_32SC1);
    for (const auto& [l, axis_true] : truth) {
      const cv::Mat one = labels == l;
      cv::Mat lab(labels.size(), CV_32SC1, cv::Scalar(0));
      lab.setTo(1, one);
      pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
      for (int v = 0; v < H; ++v)
        for (int u = 0; u < W; ++u) {
          const float z = depth.at<float>(v, u);
          if (lab.at<int>(v, u) != 1 || std::isnan(z)) continue;
          const Eigen::Vector3d X = cam.camera_to_world(cam.backproject(u, v, z));
          cloud->push_back(pcl::PointXYZ(X.x(), X.y(), X.z()));
        }
      if (cloud->size() < 100) continue;
      double best_ours = INFINITY, best_pcl = INFINITY, e_ours = 90.0, e_pcl = 90.0;
      for (int k = 0; k < repeat; ++k) {
        const double c0 = cpu_ms();
        const ev::IdentifyResult r = ev::identify_segments(depth, cam, catalog, cfg, lab);
        best_ours = std::min(best_ours, cpu_ms() - c0);
        if (!r.detections.empty()) e_ours = angle_deg(r.detections[0].axis, axis_true);
      }
      for (int k = 0; k < repeat; ++k) {
        const double c0 = cpu_ms();
        const pcl::ModelCoefficients coef = pcl_cylinder(cloud, r_lo - 2.0, r_hi + 2.0);  // any catalog type
        best_pcl = std::min(best_pcl, cpu_ms() - c0);
        e_pcl = coef.values.size() == 7 ? angle_deg(Eigen::Vector3d(coef.values[3], coef.values[4], coef.values[5]),
                                                    axis_true)
                                        : 90.0;
      }
      std::string name = dir.substr(dir.find_last_of('/') + 1) + " / " + std::to_string(l);
      std::printf("%-28s %6zu %9.2f %9.2f %6.2fx %10.3f %10.3f\n", name.c_str(), cloud->size(), best_ours, best_pcl,
                  best_pcl / best_ours, e_ours, e_pcl);
      sum_ours += best_ours;
      sum_pcl += best_pcl;
      sum_eo += e_ours;
      sum_ep += e_pcl;
      ++n_obj;
    }
  }
  if (n_obj)
    std::printf("mean over %d objects: ours %.2f ms, PCL %.2f ms, ratio %.2fx (goal >= 10x); axis error ours %.3f deg, "
                "PCL %.3f deg\n",
                n_obj, sum_ours / n_obj, sum_pcl / n_obj, sum_pcl / sum_ours, sum_eo / n_obj, sum_ep / n_obj);
  return 0;
}
