#include "core/recording.hpp"

#include <filesystem>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "core/io_detail.hpp"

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
    if (!j.is_object() || !j.contains(key)) throw Error(file, "key " + path + key, "missing");
    return j.at(key);
  }
  template <typename T>
  T get(const json& j, const std::string& key, const std::string& path) const {
    try {
      return at(j, key, path).get<T>();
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
    for (const auto& f : v.frames)
      frames.push_back({{"file", f.file}, {"pattern", f.pattern}, {"exposure", f.exposure}, {"timestamp", f.timestamp}});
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
         {"views", views}};
  if (!m.scene.empty()) j["scene"] = m.scene;
  const std::string path = (std::filesystem::path(dir) / "manifest.json").string();
  const std::string text = j.dump(2) + "\n";
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, text.data(), text.size(), path); });
}

Manifest read_manifest(const std::string& dir) {
  const std::string path = (std::filesystem::path(dir) / "manifest.json").string();
  const auto bytes = detail::read_file_bytes(path);
  json j;
  try {
    j = json::parse(bytes.data(), bytes.data() + bytes.size());
  } catch (const json::parse_error& e) {
    throw Error(path, fmt::format("byte {}", e.byte), "not valid JSON");
  }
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
  const json& views = r.at(j, "views", "");
  for (std::size_t i = 0; i < views.size(); ++i) {
    const std::string vp = fmt::format("views[{}].", i);
    const json& jv = views[i];
    RecordedView v;
    v.id = r.get<int>(jv, "id", vp);
    v.turntable_deg = r.get<double>(jv, "turntable_deg", vp);
    v.pose = r.mat(jv, "pose", vp, 4, 4);
    if (jv.contains("truth")) v.truth = r.get<std::string>(jv, "truth", vp);
    if (jv.contains("mask")) v.mask = r.get<std::string>(jv, "mask", vp);
    const json& frames = r.at(jv, "frames", vp);
    for (std::size_t k = 0; k < frames.size(); ++k) {
      const std::string fp = fmt::format("{}frames[{}].", vp, k);
      v.frames.push_back({r.get<std::string>(frames[k], "file", fp), r.get<std::string>(frames[k], "pattern", fp),
                          r.get<double>(frames[k], "exposure", fp), r.get<double>(frames[k], "timestamp", fp)});
    }
    const auto expected = pattern_frames(s).size();
    if (v.frames.size() != expected)
      throw Error(path, "key " + vp + "frames", fmt::format("{} frames for a pattern set of {}", v.frames.size(), expected));
    m.views.push_back(std::move(v));
  }
  if (j.contains("scene")) m.scene = r.get<std::string>(j, "scene", "");
  return m;
}

void write_frame(const std::string& path, const std::vector<std::uint16_t>& px, int w, int h, int bit_depth) {
  if (px.size() != static_cast<std::size_t>(w) * static_cast<std::size_t>(h))
    throw Error(path, "", fmt::format("{} pixels for a {} x {} frame", px.size(), w, h));
  cv::Mat img;
  if (bit_depth <= 8) {
    img.create(h, w, CV_8U);
    for (std::size_t i = 0; i < px.size(); ++i) img.data[i] = static_cast<std::uint8_t>(px[i]);
  } else {
    img = cv::Mat(h, w, CV_16U, const_cast<std::uint16_t*>(px.data())).clone();
  }
  std::vector<std::uint8_t> png;
  if (!cv::imencode(".png", img, png, {cv::IMWRITE_PNG_COMPRESSION, 1})) throw Error(path, "", "PNG encoding failed");
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, png.data(), png.size(), path); });
}

std::vector<std::uint16_t> read_frame(const std::string& path, int& w, int& h) {
  const cv::Mat img = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (img.empty()) throw Error(path, "", "not a readable image");
  if (img.channels() != 1) throw Error(path, "", fmt::format("{} channels; frames are single-channel", img.channels()));
  w = img.cols;
  h = img.rows;
  std::vector<std::uint16_t> px(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      px[static_cast<std::size_t>(y) * w + x] = img.depth() == CV_8U ? img.at<std::uint8_t>(y, x) : img.at<std::uint16_t>(y, x);
  if (img.depth() != CV_8U && img.depth() != CV_16U) throw Error(path, "", "frames are 8 or 16 bit");
  return px;
}

}  // namespace scanpipe
