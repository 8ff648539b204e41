// PCD and PLY point clouds through PCL's readers (the only translation unit that includes PCL).
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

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

/// PCL's PCD reader dereferences fields it has not found when the header is malformed (a file
/// without FIELDS kills the process), and its ASCII parser turns "abc" into 0. So the header is
/// checked here first, and ASCII data line by line; binary data must be as long as it says.
void check_pcd(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileFormatError(path, "cannot open the file");
  std::vector<std::string> keys;
  std::vector<std::vector<std::string>> values;
  std::string line, data;
  for (int n = 0; std::getline(in, line); ++n) {
    if (n > 64) break;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string key, v;
    ls >> key;
    std::vector<std::string> vals;
    while (ls >> v) vals.push_back(v);
    keys.push_back(key);
    values.push_back(vals);
    if (key == "DATA") {
      if (vals.size() != 1) throw FileFormatError(path, "PCD header: DATA needs one of ascii, binary, binary_compressed");
      data = vals[0];
      break;
    }
  }
  auto get = [&](const std::string& key, bool required) -> const std::vector<std::string>* {
    for (size_t i = 0; i < keys.size(); ++i)
      if (keys[i] == key) return &values[i];
    if (required) throw FileFormatError(path, "not a PCD file: the header has no " + key + " line");
    return nullptr;
  };
  get("DATA", true);
  const auto& fields = *get("FIELDS", true);
  const auto& size = *get("SIZE", true);
  const auto& type = *get("TYPE", true);
  const auto* count = get("COUNT", false);
  if (fields.empty()) throw FileFormatError(path, "PCD header: FIELDS lists no field");
  if (size.size() != fields.size() || type.size() != fields.size() || (count && count->size() != fields.size()))
    throw FileFormatError(path, "PCD header: FIELDS, SIZE, TYPE and COUNT have different lengths");
  auto positive = [&](const std::string& key, const std::string& text) {
    char* end = nullptr;
    const long long v = std::strtoll(text.c_str(), &end, 10);
    if (end == text.c_str() || *end != '\0' || v < 0)
      throw FileFormatError(path, "PCD header: " + key + " '" + text + "' is not a non-negative integer");
    return v;
  };
  long long point_bytes = 0, values_per_point = 0;
  for (size_t i = 0; i < fields.size(); ++i) {
    const long long sz = positive("SIZE", size[i]), c = count ? positive("COUNT", (*count)[i]) : 1;
    if (sz != 1 && sz != 2 && sz != 4 && sz != 8) throw FileFormatError(path, "PCD header: SIZE " + size[i] + " is not 1, 2, 4 or 8");
    if (type[i] != "F" && type[i] != "I" && type[i] != "U") throw FileFormatError(path, "PCD header: TYPE " + type[i] + " is not F, I or U");
    point_bytes += sz * c;
    values_per_point += c;
  }
  const auto& w = *get("WIDTH", true);
  const auto& h = *get("HEIGHT", true);
  if (w.size() != 1 || h.size() != 1) throw FileFormatError(path, "PCD header: WIDTH and HEIGHT take one number each");
  const long long width = positive("WIDTH", w[0]), height = positive("HEIGHT", h[0]);
  const auto* pts = get("POINTS", false);
  if (pts && (pts->size() != 1 || positive("POINTS", (*pts)[0]) != width * height))
    throw FileFormatError(path, "PCD header: POINTS differs from WIDTH x HEIGHT");
  const long long n = width * height;
  if (data == "ascii") {
    for (long long i = 0; i < n; ++i) {
      if (!std::getline(in, line)) throw FileFormatError(path, "PCD data ends after " + std::to_string(i) + " of " + std::to_string(n) + " points");
      std::istringstream ls(line);
      std::string tok;
      long long k = 0;
      for (; ls >> tok; ++k) {
        char* end = nullptr;
        std::strtod(tok.c_str(), &end);
        if (end == tok.c_str() || *end != '\0')
          throw FileFormatError(path, "PCD point " + std::to_string(i) + ": '" + tok + "' is not a number");
      }
      if (k != values_per_point)
        throw FileFormatError(path, "PCD point " + std::to_string(i) + " has " + std::to_string(k) + " values, the header says " +
                                        std::to_string(values_per_point));
    }
  } else if (data == "binary") {
    const std::streamoff here = in.tellg();
    in.seekg(0, std::ios::end);
    if (in.tellg() - here < n * point_bytes) throw FileFormatError(path, "PCD binary data is shorter than its header says");
  } else if (data != "binary_compressed") {
    throw FileFormatError(path, "PCD header: DATA '" + data + "' is not ascii, binary or binary_compressed");
  }
}

/// A PLY file starts with "ply" and a "format" line and has an end_header.
void check_ply(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  if (!std::getline(in, line) || line.rfind("ply", 0) != 0) throw FileFormatError(path, "not a PLY file (no 'ply' magic)");
  for (int n = 0; n < 4096 && std::getline(in, line); ++n)
    if (line.rfind("end_header", 0) == 0) return;
  throw FileFormatError(path, "PLY header has no end_header");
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
      check_pcd(path);
      rc = pcl::io::loadPCDFile(path, blob);
    } else if (ext == ".ply" || ext == ".PLY") {
      check_ply(path);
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
    if (std::isinf(out.points(i, 0)) || std::isinf(out.points(i, 1)) || std::isinf(out.points(i, 2)))
      throw FileFormatError(path, "point " + std::to_string(i) + " has an infinite coordinate (NaN marks invalid points)");
    if (fl) out.labels[i] = static_cast<uint32_t>(read_value(p + fl->offset, fl->datatype));
  }
  return out;
}

}  // namespace excavision::io
