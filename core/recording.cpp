#include "core/recording.hpp"

#include <algorithm>
#include <cctype>
#include <cstring>
#include <filesystem>
#include <limits>
#include <numbers>
#include <type_traits>
#include <optional>

#include <cstring>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "core/io_detail.hpp"
#include "core/yaml_reader.hpp"

namespace scanpipe {
namespace {
using nlohmann::json;

json matrix(const Eigen::MatrixXd& m) {
  json rows = json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    json row = json::array();
    for (Eigen::Index c = 0; c < m.cols(); ++c) row.push_back(m(r, c));
    rows.push_back(row);
  }
  return rows;
}

json device(const DeviceCalibration& d) {
  return {{"width", d.width}, {"height", d.height}, {"camera_matrix", matrix(d.K)},
          {"distortion", {d.distortion[0], d.distortion[1], d.distortion[2], d.distortion[3], d.distortion[4]}}};
}

struct Reader {
  std::string file;
  const json& at(const json& j, const std::string& key, const std::string& path) const {
    if (!j.is_object()) throw Error(file, "key " + (path.empty() ? key : path.substr(0, path.size() - 1)), "must be an object");
    if (!j.contains(key)) throw Error(file, "key " + path + key, "missing");
    return j.at(key);
  }
  const json& array(const json& j, const std::string& key, const std::string& path) const {
    const json& a = at(j, key, path);
    if (!a.is_array()) throw Error(file, "key " + path + key, "must be a list");
    return a;
  }
  template <typename T>
  T get(const json& j, const std::string& key, const std::string& path) const {
    const json& v = at(j, key, path);
    // nlohmann converts 4e65 to int by a plain cast (undefined, found by fuzzing): an
    // integer key takes an integer JSON number within the type's range only.
    if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
      const bool fits = v.is_number_unsigned() ? v.get<std::uint64_t>() <= static_cast<std::uint64_t>(std::numeric_limits<T>::max())
                        : v.is_number_integer() ? v.get<std::int64_t>() >= static_cast<std::int64_t>(std::numeric_limits<T>::min()) &&
                                                      (v.get<std::int64_t>() < 0 || static_cast<std::uint64_t>(v.get<std::int64_t>()) <=
                                                                                        static_cast<std::uint64_t>(std::numeric_limits<T>::max()))
                                                : false;
      if (v.is_number() && !fits) throw Error(file, "key " + path + key, fmt::format("must be an integer in {}..{} ({})", std::numeric_limits<T>::min(), std::numeric_limits<T>::max(), v.dump()));
    }
    try {
      return v.get<T>();
    } catch (const json::exception&) {
      throw Error(file, "key " + path + key, fmt::format("has the wrong type ({})", at(j, key, path).dump()));
    }
  }
  Eigen::MatrixXd mat(const json& j, const std::string& key, const std::string& path, int rows, int cols) const {
    const auto v = get<std::vector<std::vector<double>>>(j, key, path);
    if (static_cast<int>(v.size()) != rows) throw Error(file, "key " + path + key, fmt::format("needs {} rows", rows));
    Eigen::MatrixXd m(rows, cols);
    for (int r = 0; r < rows; ++r) {
      if (static_cast<int>(v[static_cast<std::size_t>(r)].size()) != cols)
        throw Error(file, "key " + path + key, fmt::format("needs {} columns", cols));
      for (int c = 0; c < cols; ++c) m(r, c) = v[static_cast<std::size_t>(r)][static_cast<std::size_t>(c)];
    }
    return m;
  }
  DeviceCalibration dev(const json& j, const std::string& path) const {
    DeviceCalibration d;
    d.width = get<int>(j, "width", path);
    d.height = get<int>(j, "height", path);
    d.K = mat(j, "camera_matrix", path, 3, 3);
    const auto dist = get<std::vector<double>>(j, "distortion", path);
    if (dist.size() != 5) throw Error(file, "key " + path + "distortion", "needs k1, k2, p1, p2, k3");
    for (int i = 0; i < 5; ++i) d.distortion[static_cast<std::size_t>(i)] = dist[static_cast<std::size_t>(i)];
    return d;
  }
};
}  // namespace

void write_manifest(const std::string& dir, const Manifest& m) {
  const auto& p = m.patterns;
  json views = json::array();
  for (const auto& v : m.views) {
    json frames = json::array();
    for (const auto& f : v.frames) {
      json jf{{"file", f.file}, {"pattern", f.pattern}, {"exposure", f.exposure}, {"timestamp", f.timestamp}};
      if (f.frame_id || f.camera_timestamp_ns) {
        jf["frame_id"] = f.frame_id;
        jf["camera_timestamp_ns"] = f.camera_timestamp_ns;
        jf["attempts"] = f.attempts;
      }
      frames.push_back(jf);
    }
    json jv{{"id", v.id}, {"turntable_deg", v.turntable_deg}, {"pose", matrix(v.pose)}, {"frames", frames}};
    if (!v.truth.empty()) jv["truth"] = v.truth;
    if (!v.mask.empty()) jv["mask"] = v.mask;
    views.push_back(jv);
  }
  json j{{"format", "scanpipe-recording-1"},
         {"software", m.software},
         {"source", m.source},
         {"bit_depth", m.bit_depth},
         {"seed", m.seed},
         {"camera", device(m.camera)},
         {"projector", device(m.projector)},
         {"projector_from_camera", {{"R", matrix(m.R)}, {"T", {m.T.x(), m.T.y(), m.T.z()}}}},
         {"patterns",
          {{"width", p.width}, {"height", p.height}, {"gray_columns", p.gray_columns}, {"gray_rows", p.gray_rows},
           {"inverse", p.inverse}, {"phase_steps", p.phase_steps}, {"phase_period", p.phase_period}, {"phase_rows", p.phase_rows},
           {"heterodyne_periods", p.heterodyne_periods}}},
         {"views", views},
         {"complete", m.complete}};
  if (!m.scene.empty()) j["scene"] = m.scene;
  if (!m.capture.empty()) j["capture"] = m.capture;
  const std::string path = (std::filesystem::path(dir) / "manifest.json").string();
  const std::string text = j.dump(2) + "\n";
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, text.data(), text.size(), path); });
}

namespace {
// JSON with every object's keys checked for duplicates as it is parsed (nlohmann keeps
// the last of two silently).
json parse_strict(std::string_view text, const std::string& path) {
  std::vector<std::vector<std::string>> keys;
  std::string duplicate;
  const json::parser_callback_t check = [&](int /*depth*/, json::parse_event_t event, json& parsed) {
    if (event == json::parse_event_t::object_start) keys.emplace_back();
    if (event == json::parse_event_t::object_end && !keys.empty()) keys.pop_back();
    if (event == json::parse_event_t::key && !keys.empty() && duplicate.empty()) {
      const std::string k = parsed.get<std::string>();
      if (std::find(keys.back().begin(), keys.back().end(), k) != keys.back().end()) duplicate = k;
      keys.back().push_back(k);
    }
    return true;
  };
  json j;
  try {
    j = json::parse(text.begin(), text.end(), check);
  } catch (const json::parse_error& e) {
    throw Error(path, fmt::format("byte {}", e.byte), "not valid JSON");
  } catch (const json::exception& e) {
    throw Error(path, "", "not valid JSON (a number out of range?)");
  }
  if (!duplicate.empty()) throw Error(path, "key " + duplicate, "given twice in one object");
  return j;
}

bool finite(const Eigen::MatrixXd& m) { return m.allFinite(); }

void check_device(const DeviceCalibration& d, const std::string& path, const std::string& key) {
  if (d.width < 1 || d.width > 65535 || d.height < 1 || d.height > 65535)
    throw Error(path, "key " + key + ".width", fmt::format("{} x {} is no image size", d.width, d.height));
  const Eigen::Matrix3d& K = d.K;
  if (!finite(K) || !(K(0, 0) > 0) || !(K(1, 1) > 0) || K(1, 0) != 0 || K(2, 0) != 0 || K(2, 1) != 0 || K(2, 2) != 1)
    throw Error(path, "key " + key + ".camera_matrix",
                "is no pinhole camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0");
  for (double v : d.distortion)
    if (!std::isfinite(v)) throw Error(path, "key " + key + ".distortion", "holds a value that is not finite");
}

bool is_rotation(const Eigen::Matrix3d& R) {
  return finite(R) && (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-6 && std::abs(R.determinant() - 1) < 1e-6;
}

// A frame or truth file: relative, inside the recording.
void check_relative(const std::string& file, const std::string& path, const std::string& key) {
  const std::filesystem::path p(file);
  if (file.empty() || p.is_absolute()) throw Error(path, "key " + key, fmt::format("'{}' must be a path inside the recording", file));
  for (const auto& part : p)
    if (part == "..") throw Error(path, "key " + key, fmt::format("'{}' leaves the recording", file));
}

}  // namespace

static void check_consistency(const Manifest& m, const std::string& path) {
  if (m.bit_depth < 8 || m.bit_depth > 16) throw Error(path, "key bit_depth", fmt::format("{} is not 8..16", m.bit_depth));
  check_calibration(m, path);
  if (m.patterns.width != m.projector.width || m.patterns.height != m.projector.height)
    throw Error(path, "key patterns.width",
                fmt::format("the pattern set is {} x {}, the projector {} x {}", m.patterns.width, m.patterns.height, m.projector.width,
                            m.projector.height));
  const auto expected = pattern_frames(m.patterns);
  std::vector<std::string> files;
  std::vector<int> ids;
  for (std::size_t i = 0; i < m.views.size(); ++i) {
    const RecordedView& v = m.views[i];
    const std::string vp = fmt::format("views[{}].", i);
    if (std::find(ids.begin(), ids.end(), v.id) != ids.end()) throw Error(path, "key " + vp + "id", fmt::format("view id {} given twice", v.id));
    ids.push_back(v.id);
    if (!finite(v.pose) || !is_rotation(v.pose.topLeftCorner<3, 3>()) || v.pose.row(3) != Eigen::RowVector4d(0, 0, 0, 1))
      throw Error(path, "key " + vp + "pose", "is not a rigid motion (rotation, translation, last row 0 0 0 1)");
    if (!std::isfinite(v.turntable_deg)) throw Error(path, "key " + vp + "turntable_deg", "is not finite");
    for (std::size_t k = 0; k < v.frames.size(); ++k) {
      const RecordedFrame& f = v.frames[k];
      const std::string fp = fmt::format("{}frames[{}].", vp, k);
      check_relative(f.file, path, fp + "file");
      const std::string normal = std::filesystem::path(f.file).lexically_normal().string();
      if (std::find(files.begin(), files.end(), normal) != files.end())
        throw Error(path, "key " + fp + "file", fmt::format("'{}' is named by another frame too", f.file));
      files.push_back(normal);
      if (f.pattern != frame_name(expected[k]))
        throw Error(path, "key " + fp + "pattern",
                    fmt::format("'{}' where the pattern set's frame {} is '{}'", f.pattern, k, frame_name(expected[k])));
      if (!(f.exposure > 0) || !std::isfinite(f.exposure)) throw Error(path, "key " + fp + "exposure", "must be a positive number");
      if (!std::isfinite(f.timestamp)) throw Error(path, "key " + fp + "timestamp", "is not finite");
    }
    if (!v.truth.empty()) check_relative(v.truth, path, vp + "truth");
    if (!v.mask.empty()) check_relative(v.mask, path, vp + "mask");
  }
}

void check_calibration(const Manifest& m, const std::string& path) {
  check_device(m.camera, path, "camera");
  check_device(m.projector, path, "projector");
  if (!is_rotation(m.R)) throw Error(path, "key projector_from_camera.R", "is not a rotation matrix");
  if (!m.T.allFinite()) throw Error(path, "key projector_from_camera.T", "holds a value that is not finite");
  if (!(m.T.norm() > 1e-6))
    throw Error(path, "key projector_from_camera.T", "is zero: with no baseline between camera and projector nothing can be triangulated");
}

namespace {
// The images of a plain folder in the order their numbers say: "img_7.png" before
// "img_10.png". A number used twice (img1.png, img01.png) is ambiguous and refused.
std::vector<std::string> numbered_images(const std::string& dir, const std::string& described_by) {
  namespace fs = std::filesystem;
  std::vector<std::pair<std::uint64_t, std::string>> found;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string ext = e.path().extension().string();
    if (!e.is_regular_file() || (ext != ".png" && ext != ".pgm")) continue;
    const std::string stem = e.path().stem().string();
    std::size_t k = stem.size();
    while (k > 0 && std::isdigit(static_cast<unsigned char>(stem[k - 1]))) --k;
    if (k == stem.size() || stem.size() - k > 18) continue;  // no number: not a frame
    found.emplace_back(std::stoull(stem.substr(k)), e.path().filename().string());
  }
  std::sort(found.begin(), found.end());
  for (std::size_t i = 1; i < found.size(); ++i)
    if (found[i].first == found[i - 1].first)
      throw Error(described_by, "images", fmt::format("{} and {} carry the same number", found[i - 1].second, found[i].second));
  std::vector<std::string> names;
  for (auto& f : found) names.push_back(std::move(f.second));
  return names;
}

// A plain folder of numbered images and a small images.yaml: the calibration file, the
// pattern set (a rig file's patterns: keys), the bit depth and the turntable angles.
// Consecutive runs of the pattern set's frame count make the views.
Manifest read_image_folder(const std::string& dir) {
  const std::string path = (std::filesystem::path(dir) / "images.yaml").string();
  const YAML::Node root = load_yaml_file(path);
  const YamlReader r{path};
  r.check_keys(root, "", {"calibration", "bit_depth", "patterns", "turntable_deg"});
  Manifest m;
  m.source = "images";
  std::string calibration;
  r.get(root, "calibration", "", calibration);
  if (calibration.empty()) throw Error(path, "key calibration", "missing: name the calibration file (scanpipe calibrate writes one)");
  check_relative(calibration, path, "calibration");
  read_calibration((std::filesystem::path(dir) / calibration).string(), m);
  r.get(root, "bit_depth", "", m.bit_depth);
  if (m.bit_depth < 8 || m.bit_depth > 16) throw Error(path, "key bit_depth", fmt::format("must be 8 to 16, got {}", m.bit_depth));
  m.patterns.width = m.projector.width;
  m.patterns.height = m.projector.height;
  read_pattern_set(r, root["patterns"], "patterns.", m.patterns);
  try {
    validate(m.patterns);
  } catch (const Error& e) {
    throw Error(path, "key patterns." + e.where(), e.problem());
  }
  const auto frames = pattern_frames(m.patterns);
  const auto images = numbered_images(dir, path);
  if (images.empty() || images.size() % frames.size() != 0)
    throw Error(path, "images", fmt::format("{} numbered images (.png, .pgm) in {}: not whole views of {} frames", images.size(), dir, frames.size()));
  std::vector<double> angles;
  r.get(root, "turntable_deg", "", angles);
  const std::size_t views = images.size() / frames.size();
  if (!angles.empty() && angles.size() != views)
    throw Error(path, "key turntable_deg", fmt::format("{} angles for {} views", angles.size(), views));
  for (std::size_t v = 0; v < views; ++v) {
    RecordedView view;
    view.id = static_cast<int>(v);
    view.turntable_deg = angles.empty() ? 0 : angles[v];
    for (std::size_t k = 0; k < frames.size(); ++k) view.frames.push_back({images[v * frames.size() + k], frame_name(frames[k]), 1.0, 0});
    m.views.push_back(std::move(view));
  }
  check_consistency(m, path);
  return m;
}
}  // namespace

Manifest read_manifest(const std::string& dir) {
  const std::string path = (std::filesystem::path(dir) / "manifest.json").string();
  std::error_code ec;
  if (!std::filesystem::exists(path, ec) && std::filesystem::is_regular_file(std::filesystem::path(dir) / "images.yaml", ec))
    return read_image_folder(dir);
  const auto bytes = detail::read_file_bytes(path);
  return parse_manifest(bytes.view(), path);
}

Manifest parse_manifest(std::string_view text, const std::string& path) {
  const json j = parse_strict(text, path);
  const Reader r{path};
  if (r.get<std::string>(j, "format", "") != "scanpipe-recording-1") throw Error(path, "key format", "not a scanpipe recording");
  Manifest m;
  m.software = r.get<std::string>(j, "software", "");
  m.source = r.get<std::string>(j, "source", "");
  m.bit_depth = r.get<int>(j, "bit_depth", "");
  m.seed = r.get<std::uint64_t>(j, "seed", "");
  m.camera = r.dev(r.at(j, "camera", ""), "camera.");
  m.projector = r.dev(r.at(j, "projector", ""), "projector.");
  const json& pc = r.at(j, "projector_from_camera", "");
  m.R = r.mat(pc, "R", "projector_from_camera.", 3, 3);
  const auto T = r.get<std::vector<double>>(pc, "T", "projector_from_camera.");
  if (T.size() != 3) throw Error(path, "key projector_from_camera.T", "needs 3 values");
  m.T = {T[0], T[1], T[2]};
  const json& p = r.at(j, "patterns", "");
  auto& s = m.patterns;
  s.width = r.get<int>(p, "width", "patterns.");
  s.height = r.get<int>(p, "height", "patterns.");
  s.gray_columns = r.get<bool>(p, "gray_columns", "patterns.");
  s.gray_rows = r.get<bool>(p, "gray_rows", "patterns.");
  s.inverse = r.get<bool>(p, "inverse", "patterns.");
  s.phase_steps = r.get<int>(p, "phase_steps", "patterns.");
  s.phase_period = r.get<double>(p, "phase_period", "patterns.");
  s.phase_rows = r.get<bool>(p, "phase_rows", "patterns.");
  if (p.contains("heterodyne_periods")) s.heterodyne_periods = r.get<std::vector<double>>(p, "heterodyne_periods", "patterns.");
  try {
    validate(s);
  } catch (const Error& e) {
    throw Error(path, "key " + e.where(), e.problem());
  }
  const json& views = r.array(j, "views", "");
  for (std::size_t i = 0; i < views.size(); ++i) {
    const std::string vp = fmt::format("views[{}].", i);
    const json& jv = views[i];
    RecordedView v;
    v.id = r.get<int>(jv, "id", vp);
    v.turntable_deg = r.get<double>(jv, "turntable_deg", vp);
    v.pose = r.mat(jv, "pose", vp, 4, 4);
    if (jv.contains("truth")) v.truth = r.get<std::string>(jv, "truth", vp);
    if (jv.contains("mask")) v.mask = r.get<std::string>(jv, "mask", vp);
    const json& frames = r.array(jv, "frames", vp);
    for (std::size_t k = 0; k < frames.size(); ++k) {
      const std::string fp = fmt::format("{}frames[{}].", vp, k);
      RecordedFrame f{r.get<std::string>(frames[k], "file", fp), r.get<std::string>(frames[k], "pattern", fp),
                      r.get<double>(frames[k], "exposure", fp), r.get<double>(frames[k], "timestamp", fp)};
      if (frames[k].contains("frame_id")) {
        f.frame_id = r.get<std::uint64_t>(frames[k], "frame_id", fp);
        f.camera_timestamp_ns = r.get<std::uint64_t>(frames[k], "camera_timestamp_ns", fp);
        f.attempts = r.get<int>(frames[k], "attempts", fp);
      }
      v.frames.push_back(std::move(f));
    }
    const auto expected = pattern_frames(s).size();
    if (v.frames.size() != expected)
      throw Error(path, "key " + vp + "frames", fmt::format("{} frames for a pattern set of {}", v.frames.size(), expected));
    m.views.push_back(std::move(v));
  }
  if (j.contains("scene")) m.scene = r.get<std::string>(j, "scene", "");
  if (j.contains("complete")) m.complete = r.get<bool>(j, "complete", "");
  if (j.contains("capture")) {
    if (!j["capture"].is_object()) throw Error(path, "key capture", "must be an object");
    m.capture = j["capture"];
  }
  if (!m.scene.empty()) check_relative(m.scene, path, "scene");
  check_consistency(m, path);
  return m;
}

FrameFormat frame_format_from_name(const std::string& name) {
  if (name == "png") return FrameFormat::png;
  if (name == "pgm") return FrameFormat::pgm;
  throw Error("", "frame format", fmt::format("'{}' is neither png nor pgm", name));
}

const char* extension(FrameFormat f) { return f == FrameFormat::png ? ".png" : ".pgm"; }

namespace {
bool is_pgm_name(const std::string& path) { return std::filesystem::path(path).extension() == ".pgm"; }

// Binary Netpbm: "P5 <width> <height> <maxval>", one blank, then the samples (16-bit
// ones big endian, as the format says).
std::vector<std::uint8_t> encode_pgm(const std::vector<std::uint16_t>& px, int w, int h, int bit_depth) {
  const bool wide = bit_depth > 8;
  const std::string head = fmt::format("P5\n{} {}\n{}\n", w, h, wide ? 65535 : 255);
  std::vector<std::uint8_t> out(head.begin(), head.end());
  out.reserve(head.size() + px.size() * (wide ? 2 : 1));
  for (const std::uint16_t v : px) {
    if (wide) out.push_back(static_cast<std::uint8_t>(v >> 8));
    out.push_back(static_cast<std::uint8_t>(wide ? v & 0xff : v));
  }
  return out;
}
}  // namespace

void write_frame(const std::string& path, const std::vector<std::uint16_t>& px, int w, int h, int bit_depth) {
  if (px.size() != static_cast<std::size_t>(w) * static_cast<std::size_t>(h))
    throw Error(path, "", fmt::format("{} pixels for a {} x {} frame", px.size(), w, h));
  std::vector<std::uint8_t> bytes;
  if (is_pgm_name(path)) {
    bytes = encode_pgm(px, w, h, bit_depth);
  } else {
    cv::Mat img;
    if (bit_depth <= 8) {
      img.create(h, w, CV_8U);
      for (std::size_t i = 0; i < px.size(); ++i) img.data[i] = static_cast<std::uint8_t>(px[i]);
    } else {
      img = cv::Mat(h, w, CV_16U, const_cast<std::uint16_t*>(px.data())).clone();
    }
    if (!cv::imencode(".png", img, bytes, {cv::IMWRITE_PNG_COMPRESSION, 1})) throw Error(path, "", "PNG encoding failed");
  }
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, bytes.data(), bytes.size(), path); });
}

namespace {
// A PNG's size, depth and colour type from its header, read before anything is decoded.
struct PngHeader {
  std::uint32_t width = 0, height = 0;
  int depth = 0, colour = 0;
};
std::optional<PngHeader> png_header(std::string_view b) {
  static const char magic[8] = {'\x89', 'P', 'N', 'G', '\r', '\n', '\x1a', '\n'};
  if (b.size() < 33 || std::memcmp(b.data(), magic, 8) != 0 || b.substr(12, 4) != "IHDR") return std::nullopt;
  auto be32 = [&](std::size_t at) {
    return (std::uint32_t{static_cast<unsigned char>(b[at])} << 24) | (std::uint32_t{static_cast<unsigned char>(b[at + 1])} << 16) |
           (std::uint32_t{static_cast<unsigned char>(b[at + 2])} << 8) | std::uint32_t{static_cast<unsigned char>(b[at + 3])};
  };
  return PngHeader{be32(16), be32(20), static_cast<unsigned char>(b[24]), static_cast<unsigned char>(b[25])};
}

// Walks the chunks (length, type, data, CRC) up to IEND, so a truncated file is told
// here rather than by libpng's own messages. "" when whole, else what is wrong.
std::string png_structure_problem(std::string_view b) {
  std::size_t at = 8;
  while (true) {
    if (b.size() - at < 12) return fmt::format("truncated at byte {} (no IEND chunk)", b.size());
    const std::uint32_t len = (std::uint32_t{static_cast<unsigned char>(b[at])} << 24) | (std::uint32_t{static_cast<unsigned char>(b[at + 1])} << 16) |
                              (std::uint32_t{static_cast<unsigned char>(b[at + 2])} << 8) | std::uint32_t{static_cast<unsigned char>(b[at + 3])};
    if (len > b.size() - at - 12) return fmt::format("truncated: the chunk at byte {} runs past the end", at);
    const bool end = b.substr(at + 4, 4) == "IEND";
    at += 12 + len;
    if (end) return at == b.size() ? "" : fmt::format("{} bytes follow the IEND chunk", b.size() - at);
  }
}

cv::Mat decode_png(const detail::FileBytes& bytes, const std::string& path, const std::string& where = "") {
  if (const std::string problem = png_structure_problem(bytes.view()); !problem.empty())
    throw Error(path, where, "not a readable PNG image: " + problem);
  const cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
  cv::Mat img;
  try {
    img = cv::imdecode(raw, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception&) {
  }
  if (img.empty()) throw Error(path, where, "not a readable PNG image (corrupt)");
  return img;
}

struct PgmImage {
  std::uint32_t width = 0, height = 0, maxval = 0;
  std::size_t data = 0;  // offset of the first sample
};
// The header of a binary PGM; an error names what is wrong with it.
PgmImage pgm_header(std::string_view b, const std::string& path, const std::string& where) {
  if (b.size() < 2 || b.substr(0, 2) != "P5") throw Error(path, where, "not a binary PGM image (no P5)");
  std::size_t at = 2;
  std::uint32_t v[3] = {0, 0, 0};
  for (auto& x : v) {
    while (at < b.size() && (std::isspace(static_cast<unsigned char>(b[at])) || b[at] == '#')) {
      if (b[at] == '#')
        while (at < b.size() && b[at] != '\n') ++at;
      else
        ++at;
    }
    std::size_t digits = 0;
    std::uint64_t n = 0;
    while (at < b.size() && std::isdigit(static_cast<unsigned char>(b[at])) && digits < 10) n = n * 10 + static_cast<std::uint64_t>(b[at++] - '0'), ++digits;
    if (!digits || n == 0 || n > 0xffffffu) throw Error(path, where, "a PGM header with a missing or bad width, height or maxval");
    x = static_cast<std::uint32_t>(n);
  }
  if (at >= b.size() || !std::isspace(static_cast<unsigned char>(b[at]))) throw Error(path, where, "a PGM header not ended by a blank");
  const PgmImage img{v[0], v[1], v[2], at + 1};
  if (img.maxval != 255 && img.maxval != 65535) throw Error(path, where, fmt::format("PGM maxval {}; frames are 255 or 65535", img.maxval));
  const std::size_t need = std::size_t{img.width} * img.height * (img.maxval > 255 ? 2 : 1);
  if (b.size() - img.data != need)
    throw Error(path, where, fmt::format("{} bytes of samples for a {} x {} PGM, {} expected", b.size() - img.data, img.width, img.height, need));
  return img;
}

// 8-bit samples are widened straight into the vector, not written over a zeroed one.
std::vector<std::uint16_t> pgm_pixels(std::string_view b, const PgmImage& img) {
  const std::size_t n = std::size_t{img.width} * img.height;
  const auto* d = reinterpret_cast<const unsigned char*>(b.data() + img.data);
  if (img.maxval <= 255) return std::vector<std::uint16_t>(d, d + n);
  std::vector<std::uint16_t> px(n);
  for (std::size_t i = 0; i < n; ++i) px[i] = static_cast<std::uint16_t>((d[2 * i] << 8) | d[2 * i + 1]);
  return px;
}

// Row by row (a decoded Mat's rows may be padded), each row widened as a range.
std::vector<std::uint16_t> pixels_of(const cv::Mat& img) {
  std::vector<std::uint16_t> px;
  px.reserve(img.total());
  for (int y = 0; y < img.rows; ++y) {
    if (img.depth() == CV_8U) {
      const auto* row = img.ptr<std::uint8_t>(y);
      px.insert(px.end(), row, row + img.cols);
    } else {
      const auto* row = img.ptr<std::uint16_t>(y);
      px.insert(px.end(), row, row + img.cols);
    }
  }
  return px;
}
}  // namespace

std::vector<std::uint16_t> read_frame(const std::string& path, int& w, int& h) {
  const detail::FileBytes bytes(path);
  if (is_pgm_name(path)) {
    const PgmImage img = pgm_header(bytes.view(), path, "");
    w = static_cast<int>(img.width);
    h = static_cast<int>(img.height);
    return pgm_pixels(bytes.view(), img);
  }
  if (bytes.size() > 8 && !png_header(bytes.view())) throw Error(path, "", "not a PNG image");
  const cv::Mat img = decode_png(bytes, path);
  if (img.channels() != 1) throw Error(path, "", fmt::format("{} channels; frames are single-channel", img.channels()));
  if (img.depth() != CV_8U && img.depth() != CV_16U) throw Error(path, "", "frames are 8 or 16 bit");
  w = img.cols;
  h = img.rows;
  return pixels_of(img);
}

namespace {
std::vector<std::uint16_t> read_pgm_frame(std::string_view b, const Manifest& m, const std::string& path, const std::string& where, int want_depth) {
  const PgmImage img = pgm_header(b, path, where);
  if (img.width != static_cast<std::uint32_t>(m.camera.width) || img.height != static_cast<std::uint32_t>(m.camera.height))
    throw Error(path, where, fmt::format("{} x {} frame in a {} x {} recording", img.width, img.height, m.camera.width, m.camera.height));
  const int depth = img.maxval > 255 ? 16 : 8;
  if (depth != want_depth)
    throw Error(path, where, fmt::format("a {}-bit image in a {}-bit recording (frames are {}-bit)", depth, m.bit_depth, want_depth));
  return pgm_pixels(b, img);
}

std::vector<std::uint16_t> read_png_frame(const detail::FileBytes& bytes, const Manifest& m, const std::string& path, const std::string& where,
                                          int want_depth) {
  const auto head = png_header(bytes.view());
  if (!head) throw Error(path, where, "not a PNG image");
  if (head->width != static_cast<std::uint32_t>(m.camera.width) || head->height != static_cast<std::uint32_t>(m.camera.height))
    throw Error(path, where, fmt::format("{} x {} frame in a {} x {} recording", head->width, head->height, m.camera.width, m.camera.height));
  if (head->colour != 0)
    throw Error(path, where, "a colour image; frames are single-channel gray");
  if (head->depth != want_depth)
    throw Error(path, where, fmt::format("a {}-bit image in a {}-bit recording (frames are {}-bit PNG)", head->depth, m.bit_depth, want_depth));
  const cv::Mat img = decode_png(bytes, path, where);
  if (img.channels() != 1 || img.cols != m.camera.width || img.rows != m.camera.height)
    throw Error(path, where, "the image does not match its own header");
  return pixels_of(img);
}
}  // namespace

std::vector<std::uint16_t> read_recorded_frame(const std::string& dir, const Manifest& m, std::size_t view, std::size_t index) {
  const RecordedFrame& f = m.views.at(view).frames.at(index);
  const std::string path = (std::filesystem::path(dir) / f.file).string();
  const std::string where = fmt::format("view {} frame {} ({})", m.views[view].id, index, f.pattern);
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw Error(path, where, "missing: the manifest names this frame and the file is not there");
  const detail::FileBytes bytes(path);
  const int want_depth = m.bit_depth == 8 ? 8 : 16;
  std::vector<std::uint16_t> px;
  if (is_pgm_name(path)) {
    px = read_pgm_frame(bytes.view(), m, path, where, want_depth);
  } else {
    px = read_png_frame(bytes, m, path, where, want_depth);
  }
  const std::uint32_t top = (1u << m.bit_depth) - 1;
  const auto peak = *std::max_element(px.begin(), px.end());
  if (peak > top) throw Error(path, where, fmt::format("holds the value {}, above the {}-bit maximum {}", peak, m.bit_depth, top));
  return px;
}


Eigen::Isometry3d turntable_world_from_view(const TurntableAxis& axis, double angle_deg) {
  Eigen::Isometry3d camera_from_world = Eigen::Isometry3d::Identity();
  camera_from_world.translation() = axis.point;
  camera_from_world.linear() = Eigen::AngleAxisd(angle_deg * std::numbers::pi / 180, axis.direction.normalized()).toRotationMatrix();
  return camera_from_world.inverse();
}

void read_calibration(const std::string& path, Manifest& m) {
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::READ)) throw Error(path, "", "cannot read the calibration file");
  } catch (const cv::Exception& e) {
    throw Error(path, "", fmt::format("not a calibration file ({})", e.msg));
  }
  auto mat = [&](const char* key, int rows, int cols) {
    cv::Mat v;
    fs[key] >> v;
    if (v.rows * v.cols != rows * cols) throw Error(path, fmt::format("key {}", key), fmt::format("needs {} x {} values", rows, cols));
    v.convertTo(v, CV_64F);
    return v.reshape(1, rows);
  };
  auto integer = [&](const char* key) {
    if (fs[key].empty()) throw Error(path, fmt::format("key {}", key), "missing");
    return static_cast<int>(fs[key]);
  };
  m.camera.width = integer("camera_width");
  m.camera.height = integer("camera_height");
  m.projector.width = integer("projector_width");
  m.projector.height = integer("projector_height");
  cv::cv2eigen(mat("camera_matrix", 3, 3), m.camera.K);
  cv::cv2eigen(mat("projector_matrix", 3, 3), m.projector.K);
  const cv::Mat dc = mat("camera_distortion", 1, 5), dp = mat("projector_distortion", 1, 5);
  for (int i = 0; i < 5; ++i) {
    m.camera.distortion[static_cast<std::size_t>(i)] = dc.at<double>(i);
    m.projector.distortion[static_cast<std::size_t>(i)] = dp.at<double>(i);
  }
  cv::cv2eigen(mat("R", 3, 3), m.R);
  Eigen::MatrixXd T;
  cv::cv2eigen(mat("T", 3, 1), T);
  m.T = T.col(0);
  // The turntable's axis, when calibrated (scanpipe calibrate-turntable): both keys or none.
  if (!fs["turntable_axis_point"].empty() || !fs["turntable_axis_direction"].empty()) {
    Eigen::MatrixXd point, direction;
    cv::cv2eigen(mat("turntable_axis_point", 3, 1), point);
    cv::cv2eigen(mat("turntable_axis_direction", 3, 1), direction);
    if (!point.allFinite()) throw Error(path, "key turntable_axis_point", "is not finite");
    if (!direction.allFinite() || std::abs(direction.norm() - 1) > 1e-6)
      throw Error(path, "key turntable_axis_direction", "needs a unit vector");
    m.turntable.point = point.col(0);
    m.turntable.direction = direction.col(0);
  }
  try {
    check_calibration(m, path);
  } catch (const Error& e) {  // said in this file's key names
    static const std::pair<const char*, const char*> names[] = {
        {"key camera.camera_matrix", "key camera_matrix"}, {"key projector.camera_matrix", "key projector_matrix"},
        {"key camera.distortion", "key camera_distortion"}, {"key projector.distortion", "key projector_distortion"},
        {"key camera.width", "key camera_width"},           {"key projector.width", "key projector_width"},
        {"key projector_from_camera.R", "key R"},           {"key projector_from_camera.T", "key T"}};
    std::string where = e.where();
    for (const auto& [manifest_key, file_key] : names)
      if (where == manifest_key) where = file_key;
    throw Error(path, where, e.problem());
  }
}

}  // namespace scanpipe
