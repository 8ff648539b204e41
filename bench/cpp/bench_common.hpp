// Shared by the C++ benchmarks: this thread's CPU time and the raw arrays that
// `python bench/bench_identify.py --dump DIR` writes.
#pragma once

#include <time.h>

#include <fstream>
#include <string>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "excavision/camera.hpp"
#include "excavision/errors.hpp"

inline double cpu_ms() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return 1e3 * t.tv_sec + 1e-6 * t.tv_nsec;
}

inline cv::Mat read_raw(const std::string& path, int rows, int cols, int type) {
  cv::Mat m(rows, cols, type);
  std::ifstream f(path, std::ios::binary);
  f.read(reinterpret_cast<char*>(m.data), static_cast<std::streamsize>(m.total() * m.elemSize()));
  if (!f) throw excavision::InvalidInput("cannot read " + path);
  return m;
}

// DIR/camera.txt: "W H", then K (9), R_w2c (9), t_w2c (3), row-major.
inline excavision::Camera read_camera_txt(const std::string& dir) {
  std::ifstream cf(dir + "/camera.txt");
  int W = 0, H = 0;
  cf >> W >> H;
  Eigen::Matrix3d K, R;
  Eigen::Vector3d t;
  for (int i = 0; i < 9; ++i) cf >> K(i / 3, i % 3);
  for (int i = 0; i < 9; ++i) cf >> R(i / 3, i % 3);
  for (int i = 0; i < 3; ++i) cf >> t[i];
  if (!cf) throw excavision::InvalidInput("cannot read " + dir + "/camera.txt");
  return excavision::Camera(K, W, H, R, t);
}
