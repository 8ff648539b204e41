// Shared by the C++ benchmarks: this thread's CPU time and the raw arrays that
// `python bench/bench_identify.py --dump DIR` writes.
#pragma once

#include <time.h>

#include <fstream>
#include <string>

#include <opencv2/core.hpp>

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
