#include "excavision/io.hpp"

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "excavision/errors.hpp"

namespace excavision::io {
namespace fs = std::filesystem;
namespace {

std::vector<uchar> read_bytes(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw FileFormatError(path, "no such file");
  std::ifstream f(path, std::ios::binary);
  if (!f) throw FileFormatError(path, "cannot open for reading");
  return std::vector<uchar>((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

uint32_t be32(const uchar* p) {
  return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | uint32_t(p[3]);
}

// Walks the PNG chunk structure before decoding: libpng reports truncation through warnings on
// stderr and OpenCV may return a partly decoded image, so truncation is caught here instead.
void check_png_structure(const std::string& path, const std::vector<uchar>& b) {
  static const uchar sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (b.size() < 8 || !std::equal(sig, sig + 8, b.begin())) throw FileFormatError(path, "not a PNG file");
  size_t pos = 8;
  bool idat = false;
  while (true) {
    if (pos + 12 > b.size()) throw FileFormatError(path, "truncated PNG (no IEND chunk)");
    const uint32_t len = be32(&b[pos]);
    const std::string type(reinterpret_cast<const char*>(&b[pos + 4]), 4);
    if (len > b.size() || pos + 12 + len > b.size())
      throw FileFormatError(path, "truncated PNG (chunk '" + type + "' runs past the end of the file)");
    if (type == "IDAT") idat = true;
    if (type == "IEND") break;
    pos += 12 + len;
  }
  if (!idat) throw FileFormatError(path, "PNG has no image data");
}

cv::Mat decode_png(const std::string& path) {
  const auto bytes = read_bytes(path);
  check_png_structure(path, bytes);
  cv::Mat img;
  try {
    img = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw FileFormatError(path, std::string("PNG decoding failed: ") + e.what());
  }
  if (img.empty()) throw FileFormatError(path, "PNG decoding failed (corrupt image data)");
  return img;
}

void check_overwrite(const std::string& path, bool overwrite) {
  std::error_code ec;
  if (!overwrite && fs::exists(path, ec)) throw FileExistsError(path);
}

void write_png(const std::string& path, const cv::Mat& img) {
  std::vector<uchar> buf;
  if (!cv::imencode(".png", img, buf)) throw FileFormatError(path, "PNG encoding failed");
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) throw FileFormatError(path, "cannot open for writing");
  f.write(reinterpret_cast<const char*>(buf.data()), static_cast<std::streamsize>(buf.size()));
  if (!f) throw FileFormatError(path, "write failed");
}

}  // namespace

cv::Mat read_depth_png(const std::string& path, double depth_scale) {
  if (!std::isfinite(depth_scale) || depth_scale <= 0.0) throw InvalidInput("depth_scale must be finite and > 0");
  const cv::Mat raw = decode_png(path);
  if (raw.type() != CV_16UC1) throw FileFormatError(path, "depth PNG must be single-channel 16-bit");
  cv::Mat depth(raw.size(), CV_32FC1);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int v = 0; v < raw.rows; ++v) {
    const uint16_t* in = raw.ptr<uint16_t>(v);
    float* out = depth.ptr<float>(v);
    for (int u = 0; u < raw.cols; ++u) out[u] = in[u] == 0 ? nan : static_cast<float>(in[u] * depth_scale);
  }
  return depth;
}

void write_depth_png(const std::string& path, const cv::Mat& depth_mm, double depth_scale, bool overwrite) {
  if (!std::isfinite(depth_scale) || depth_scale <= 0.0) throw InvalidInput("depth_scale must be finite and > 0");
  validate_depth(depth_mm);
  check_overwrite(path, overwrite);
  cv::Mat raw(depth_mm.size(), CV_16UC1);
  for (int v = 0; v < depth_mm.rows; ++v) {
    const float* in = depth_mm.ptr<float>(v);
    uint16_t* out = raw.ptr<uint16_t>(v);
    for (int u = 0; u < depth_mm.cols; ++u) {
      if (std::isnan(in[u])) {
        out[u] = 0;
        continue;
      }
      const double q = std::round(in[u] / depth_scale);
      if (q < 1.0 || q > 65535.0) {
        std::ostringstream s;
        s << "depth " << in[u] << " mm at (u=" << u << ", v=" << v << ") does not fit a 16-bit PNG at depth_scale "
          << depth_scale;
        throw InvalidInput(s.str());
      }
      out[u] = static_cast<uint16_t>(q);
    }
  }
  write_png(path, raw);
}

cv::Mat read_gray_png(const std::string& path) {
  const cv::Mat img = decode_png(path);
  if (img.type() != CV_8UC1) throw FileFormatError(path, "expected an 8-bit single-channel (grey) PNG");
  return img;
}

void write_gray_png(const std::string& path, const cv::Mat& gray, bool overwrite) {
  if (gray.empty() || gray.type() != CV_8UC1) throw InvalidInput("write_gray_png: image must be non-empty uint8, one channel");
  check_overwrite(path, overwrite);
  write_png(path, gray);
}

std::map<int, SceneCamera> read_scene_camera(const std::string& path) {
  const auto bytes = read_bytes(path);
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(bytes.begin(), bytes.end());
  } catch (const nlohmann::json::exception& e) {
    throw FileFormatError(path, std::string("invalid JSON: ") + e.what());
  }
  if (!j.is_object()) throw FileFormatError(path, "scene_camera.json must be an object {im_id: camera}");
  std::map<int, SceneCamera> out;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string where = "image '" + it.key() + "'";
    int im_id = 0;
    try {
      size_t used = 0;
      im_id = std::stoi(it.key(), &used);
      if (used != it.key().size() || im_id < 0) throw std::invalid_argument("");
    } catch (const std::exception&) {
      throw FileFormatError(path, where + ": image ids must be non-negative integers");
    }
    const auto& c = it.value();
    auto numbers = [&](const char* field, size_t n, bool required) -> std::vector<double> {
      if (!c.is_object() || !c.contains(field)) {
        if (required) throw FileFormatError(path, where + ": missing field '" + field + "'");
        return {};
      }
      const auto& a = c.at(field);
      if (!a.is_array() || a.size() != n)
        throw FileFormatError(path, where + ": '" + field + "' must be a list of " + std::to_string(n) + " numbers");
      std::vector<double> v;
      for (const auto& x : a) {
        if (!x.is_number()) throw FileFormatError(path, where + ": '" + field + "' has a non-number");
        v.push_back(x.get<double>());
      }
      return v;
    };
    auto integer = [&](const char* field) {
      if (!c.contains(field) || !c.at(field).is_number_integer())
        throw FileFormatError(path, where + ": missing or non-integer field '" + field + "'");
      return c.at(field).get<int>();
    };
    const auto K = numbers("cam_K", 9, true);
    const auto R = numbers("cam_R_w2c", 9, false);
    const auto t = numbers("cam_t_w2c", 3, false);
    SceneCamera sc;
    Eigen::Matrix3d Km = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(K.data());
    Eigen::Matrix3d Rm = Eigen::Matrix3d::Identity();
    Eigen::Vector3d tm = Eigen::Vector3d::Zero();
    if (!R.empty()) Rm = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R.data());
    if (!t.empty()) tm = Eigen::Map<const Eigen::Vector3d>(t.data());
    if (c.contains("depth_scale")) {
      if (!c.at("depth_scale").is_number()) throw FileFormatError(path, where + ": 'depth_scale' must be a number");
      sc.depth_scale = c.at("depth_scale").get<double>();
      if (!(sc.depth_scale > 0.0)) throw FileFormatError(path, where + ": 'depth_scale' must be > 0");
    }
    try {
      sc.camera = Camera(Km, integer("width"), integer("height"), Rm, tm);
    } catch (const InvalidInput& e) {
      throw FileFormatError(path, where + ": " + e.what());
    }
    out[im_id] = sc;
  }
  return out;
}

}  // namespace excavision::io
