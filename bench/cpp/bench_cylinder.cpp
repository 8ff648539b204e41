// fit_cylinder (known radius) vs PCL normals + SACSegmentationFromNormals (cylinder) on the same
// points: a camera-facing half cylinder of a 75 mm shell with 30 % outliers, 0.5 mm noise.
// Prints times (wall and this thread's CPU time, mean over the trials), the ratios and the axis
// errors. One thread.   build/cpp/bench/cpp/bench_cylinder
#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>

#include <pcl/point_types.h>

#include "bench_common.hpp"
#include "excavision/cylinder_fit.hpp"
#include "pcl_baseline.hpp"

using namespace excavision;
using Clock = std::chrono::steady_clock;

static double ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

int main() {
  const int n_in = 4000, n_out = 1700;
  const double r = 37.5;
  const Eigen::Vector3d axis = Eigen::Vector3d(1, 0.35, -0.25).normalized(), p0(20, -30, 650);
  double ours_ms = 0, pcl_ms = 0, ours_err = 0, pcl_err = 0, ours_cpu = 0, pcl_cpu = 0;
  const int trials = 10;
  for (int t = 0; t < trials; ++t) {
    std::mt19937_64 g(t + 1);
    std::uniform_real_distribution<double> U(0, 1);
    std::normal_distribution<double> N(0, 0.5);
    Eigen::Vector3d up = (Eigen::Vector3d::UnitZ() - axis.z() * axis).normalized(), side = axis.cross(up);
    PointsXYZ P(n_in + n_out, 3);
    for (int i = 0; i < n_in; ++i) {
      const double s = (U(g) - 0.5) * 250, phi = (U(g) - 0.5) * M_PI;
      P.row(i) = (p0 + s * axis + (r + N(g)) * (std::cos(phi) * up + std::sin(phi) * side)).transpose();
    }
    const Eigen::Vector3d lo = P.topRows(n_in).colwise().minCoeff().transpose(),
                          hi = P.topRows(n_in).colwise().maxCoeff().transpose();
    for (int i = 0; i < n_out; ++i)
      for (int k = 0; k < 3; ++k) P(n_in + i, k) = lo[k] + U(g) * (hi[k] - lo[k]);

    double c0 = cpu_ms();
    auto a = Clock::now();
    CylinderFitOptions o;
    o.radius_mm = r;
    o.seed = t + 1;
    const Cylinder c = fit_cylinder(P, o);
    auto b = Clock::now();
    ours_cpu += cpu_ms() - c0;
    ours_ms += ms(a, b);
    ours_err += std::acos(std::min(1.0, std::abs(c.axis.dot(axis)))) * 180 / M_PI;

    pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
    for (Eigen::Index i = 0; i < P.rows(); ++i) cloud->push_back(pcl::PointXYZ(P(i, 0), P(i, 1), P(i, 2)));
    c0 = cpu_ms();
    a = Clock::now();
    const pcl::ModelCoefficients coef = pcl_cylinder(cloud, r - 2, r + 2);
    b = Clock::now();
    pcl_cpu += cpu_ms() - c0;
    pcl_ms += ms(a, b);
    if (coef.values.size() == 7) {
      const Eigen::Vector3d pa(coef.values[3], coef.values[4], coef.values[5]);
      pcl_err += std::acos(std::min(1.0, std::abs(pa.normalized().dot(axis)))) * 180 / M_PI;
    } else {
      pcl_err += 90.0;
    }
  }
  std::printf("points %d (%d outliers), %d trials\n", n_in + n_out, n_out, trials);
  std::printf("excavision fit_cylinder (known radius): %.2f ms wall, %.2f ms CPU, axis error %.3f deg\n",
              ours_ms / trials, ours_cpu / trials, ours_err / trials);
  std::printf("PCL normals + SACSegmentationFromNormals: %.2f ms wall, %.2f ms CPU, axis error %.3f deg\n",
              pcl_ms / trials, pcl_cpu / trials, pcl_err / trials);
  std::printf("speed ratio PCL / ours: %.1fx wall, %.1fx CPU (goal >= 10x)\n", pcl_ms / ours_ms, pcl_cpu / ours_cpu);
  return 0;
}
