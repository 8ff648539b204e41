#include "excavision/io.hpp"

#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <zlib.h>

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
/// CRC-32 of the PNG specification (ISO 3309 polynomial), over a chunk's type and data.
uint32_t png_crc(const uchar* p, size_t n) {
  static const auto table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t k = 0; k < 256; ++k) {
      uint32_t c = k;
      for (int j = 0; j < 8; ++j) c = (c & 1) ? 0xedb88320u ^ (c >> 1) : c >> 1;
      t[k] = c;
    }
    return t;
  }();
  uint32_t c = 0xffffffffu;
  for (size_t i = 0; i < n; ++i) c = table[(c ^ p[i]) & 0xff] ^ (c >> 8);
  return c ^ 0xffffffffu;
}

/// The image data inflated once with zlib, and every row's filter byte checked: libpng prints
/// its errors on stderr ("libpng error: IDAT: invalid stored block lengths") before OpenCV
/// turns them into an empty Mat, and the library must not print.
void check_png_data(const std::string& path, const std::vector<uchar>& b) {
  uint32_t width = 0, height = 0;
  int bit_depth = 0, color = 0, interlace = 0;
  std::vector<uchar> z;
  for (size_t pos = 8; pos + 12 <= b.size();) {
    const uint32_t len = be32(&b[pos]);
    const std::string type(reinterpret_cast<const char*>(&b[pos + 4]), 4);
    if (type == "IHDR" && len >= 13) {
      width = be32(&b[pos + 8]), height = be32(&b[pos + 12]);
      bit_depth = b[pos + 16], color = b[pos + 17], interlace = b[pos + 20];
    }
    if (type == "IDAT") z.insert(z.end(), b.begin() + static_cast<long>(pos + 8), b.begin() + static_cast<long>(pos + 8 + len));
    if (type == "IEND") break;
    pos += 12 + len;
  }
  const int channels = color == 0 ? 1 : color == 2 ? 3 : color == 3 ? 1 : color == 4 ? 2 : color == 6 ? 4 : 0;
  if (width == 0 || height == 0 || channels == 0 || bit_depth == 0 || width > (1u << 24) || height > (1u << 24))
    throw FileFormatError(path, "corrupt PNG header (IHDR)");
  const uint64_t row = 1 + (static_cast<uint64_t>(width) * channels * bit_depth + 7) / 8;
  const uint64_t expected = row * height;
  if (interlace != 0) return;  // Adam7 rows differ in length; left to the decoder
  std::vector<uchar> out(expected + 1);
  z_stream zs{};
  if (inflateInit(&zs) != Z_OK) throw FileFormatError(path, "zlib initialisation failed");
  zs.next_in = z.data();
  zs.avail_in = static_cast<uInt>(z.size());
  zs.next_out = out.data();
  zs.avail_out = static_cast<uInt>(out.size());
  const int rc = inflate(&zs, Z_FINISH);
  const uint64_t got = zs.total_out;
  const std::string msg = zs.msg ? zs.msg : "";
  inflateEnd(&zs);
  if (rc != Z_STREAM_END)
    throw FileFormatError(path, "corrupt PNG image data (zlib: " + (msg.empty() ? std::to_string(rc) : msg) + ")");
  if (got != expected)
    throw FileFormatError(path, "PNG image data holds " + std::to_string(got) + " bytes, its header says " +
                                    std::to_string(expected));
  for (uint64_t r = 0; r < height; ++r)
    if (out[r * row] > 4) throw FileFormatError(path, "corrupt PNG image data (row " + std::to_string(r) + " has filter type " + std::to_string(out[r * row]) + ")");
}

/// Structure and chunk CRCs checked before the decoder sees the bytes: libpng reports a bad
/// CRC on stderr, and the library must not print.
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
    if (png_crc(&b[pos + 4], 4 + len) != be32(&b[pos + 8 + len]))
      throw FileFormatError(path, "corrupt PNG (CRC mismatch in chunk '" + type + "')");
    if (type == "IDAT") idat = true;
    if (type == "IEND") break;
    pos += 12 + len;
  }
  if (!idat) throw FileFormatError(path, "PNG has no image data");
  check_png_data(path, b);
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
    // BOP makes the extrinsics optional (then world = camera); one without the other is a
    // broken file. depth_scale is required: a silent default of 1 would scale depth by 10 for
    // datasets stored in 0.1 mm.
    if (R.empty() != t.empty())
      throw FileFormatError(path, where + ": 'cam_R_w2c' and 'cam_t_w2c' go together (give both or neither)");
    if (!R.empty()) Rm = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R.data());
    if (!t.empty()) tm = Eigen::Map<const Eigen::Vector3d>(t.data());
    if (!c.contains("depth_scale"))
      throw FileFormatError(path, where + ": missing field 'depth_scale' (depth_mm = PNG value * depth_scale)");
    if (!c.at("depth_scale").is_number()) throw FileFormatError(path, where + ": 'depth_scale' must be a number");
    sc.depth_scale = c.at("depth_scale").get<double>();
    if (!(sc.depth_scale > 0.0) || !std::isfinite(sc.depth_scale))
      throw FileFormatError(path, where + ": 'depth_scale' must be finite and > 0");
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
