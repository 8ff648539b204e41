// PCD and PLY point clouds through PCL's readers (the only translation unit that includes PCL).
#include <cmath>
#include <filesystem>
#include <limits>

#include <pcl/PCLPointCloud2.h>
#include <pcl/console/print.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>

#include "excavision/errors.hpp"
#include "excavision/io.hpp"

namespace excavision::io {
namespace {

// PCL reports failures on stderr; the library must not print, so its verbosity is lowered for
// the duration of a read and restored afterwards.
struct QuietPcl {
  pcl::console::VERBOSITY_LEVEL saved = pcl::console::getVerbosityLevel();
  QuietPcl() { pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS); }
  ~QuietPcl() { pcl::console::setVerbosityLevel(saved); }
};

const pcl::PCLPointField* find_field(const pcl::PCLPointCloud2& c, const std::string& name) {
  for (const auto& f : c.fields)
    if (f.name == name) return &f;
  return nullptr;
}

double read_value(const uint8_t* p, uint8_t datatype) {
  switch (datatype) {
    case pcl::PCLPointField::INT8: return *reinterpret_cast<const int8_t*>(p);
    case pcl::PCLPointField::UINT8: return *reinterpret_cast<const uint8_t*>(p);
    case pcl::PCLPointField::INT16: return *reinterpret_cast<const int16_t*>(p);
    case pcl::PCLPointField::UINT16: return *reinterpret_cast<const uint16_t*>(p);
    case pcl::PCLPointField::INT32: return *reinterpret_cast<const int32_t*>(p);
    case pcl::PCLPointField::UINT32: return *reinterpret_cast<const uint32_t*>(p);
    case pcl::PCLPointField::FLOAT32: return *reinterpret_cast<const float*>(p);
    case pcl::PCLPointField::FLOAT64: return *reinterpret_cast<const double*>(p);
    default: return std::numeric_limits<double>::quiet_NaN();
  }
}

}  // namespace

LabeledCloud read_cloud(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw FileFormatError(path, "no such file");
  const std::string ext = std::filesystem::path(path).extension().string();
  pcl::PCLPointCloud2 blob;
  int rc = -1;
  {
    QuietPcl quiet;
    if (ext == ".pcd" || ext == ".PCD") {
      rc = pcl::io::loadPCDFile(path, blob);
    } else if (ext == ".ply" || ext == ".PLY") {
      rc = pcl::io::loadPLYFile(path, blob);
    } else {
      throw FileFormatError(path, "unknown point cloud extension '" + ext + "' (expected .pcd or .ply)");
    }
  }
  if (rc < 0) throw FileFormatError(path, "PCL could not parse the file (corrupt or unsupported)");
  const auto* fx = find_field(blob, "x");
  const auto* fy = find_field(blob, "y");
  const auto* fz = find_field(blob, "z");
  if (!fx || !fy || !fz) throw FileFormatError(path, "cloud has no x, y, z fields");
  const auto* fl = find_field(blob, "label");
  const size_t n = static_cast<size_t>(blob.width) * blob.height;
  if (n == 0) throw FileFormatError(path, "cloud has no points");
  if (blob.data.size() < n * blob.point_step) throw FileFormatError(path, "cloud data is shorter than its header says");
  LabeledCloud out;
  out.width = static_cast<int>(blob.width);
  out.height = static_cast<int>(blob.height);
  out.points.resize(static_cast<Eigen::Index>(n), 3);
  if (fl) out.labels.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const uint8_t* p = blob.data.data() + i * blob.point_step;
    out.points(i, 0) = read_value(p + fx->offset, fx->datatype);
    out.points(i, 1) = read_value(p + fy->offset, fy->datatype);
    out.points(i, 2) = read_value(p + fz->offset, fz->datatype);
    if (fl) out.labels[i] = static_cast<uint32_t>(read_value(p + fl->offset, fl->datatype));
  }
  return out;
}

}  // namespace excavision::io
