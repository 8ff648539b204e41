// numpy <-> cv::Mat / Eigen conversions shared by the binding files. Conversion only.
#pragma once
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <opencv2/core.hpp>

#include "excavision/errors.hpp"

namespace excavision::py_conv {
namespace py = pybind11;

/// A 2-D float32 C-contiguous array maps onto a cv::Mat header without a copy (the array must
/// outlive the Mat: callers keep the py::array alive). Other float dtypes are converted (one
/// copy); integer, complex, object dtypes or other shapes raise InvalidInput (ev.InvalidInputError).
inline cv::Mat depth_view(const py::array& a, py::array& keep_alive, const char* what = "depth_mm") {
  if (a.ndim() != 2)
    throw InvalidInput(std::string(what) + " must be a 2-D array (H, W), got " + std::to_string(a.ndim()) + "-D");
  if (a.dtype().kind() != 'f')
    throw InvalidInput(std::string(what) + " must be a floating-point array (mm, NaN invalid), got dtype " +
                         std::string(py::str(a.dtype())));
  keep_alive = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(a);
  if (!keep_alive) throw InvalidInput(std::string(what) + ": cannot convert to float32");
  if (keep_alive.shape(0) == 0 || keep_alive.shape(1) == 0) throw InvalidInput(std::string(what) + " is empty");
  return cv::Mat(static_cast<int>(keep_alive.shape(0)), static_cast<int>(keep_alive.shape(1)), CV_32FC1,
                 const_cast<void*>(keep_alive.data()));
}

/// uint8 2-D array -> cv::Mat header (copy only when not C-contiguous).
inline cv::Mat gray_view(const py::array& a, py::array& keep_alive, const char* what = "image") {
  if (a.ndim() != 2) throw InvalidInput(std::string(what) + " must be a 2-D array (H, W)");
  if (!py::dtype::of<uint8_t>().equal(a.dtype()))
    throw InvalidInput(std::string(what) + " must be uint8, got dtype " + std::string(py::str(a.dtype())));
  keep_alive = py::array_t<uint8_t, py::array::c_style>::ensure(a);
  if (keep_alive.shape(0) == 0 || keep_alive.shape(1) == 0) throw InvalidInput(std::string(what) + " is empty");
  return cv::Mat(static_cast<int>(keep_alive.shape(0)), static_cast<int>(keep_alive.shape(1)), CV_8UC1,
                 const_cast<void*>(keep_alive.data()));
}

/// cv::Mat -> numpy without a copy: the Mat is moved to the heap and owned by a capsule.
template <typename T>
py::array_t<T> to_numpy(cv::Mat m) {
  if (!m.isContinuous()) m = m.clone();
  auto* owner = new cv::Mat(std::move(m));
  py::capsule free_when_done(owner, [](void* p) { delete static_cast<cv::Mat*>(p); });
  const ssize_t ch = owner->channels();
  std::vector<ssize_t> shape{owner->rows, owner->cols};
  if (ch > 1) shape.push_back(ch);
  return py::array_t<T>(shape, reinterpret_cast<T*>(owner->data), free_when_done);
}

}  // namespace excavision::py_conv
