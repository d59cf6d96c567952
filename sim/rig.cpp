#include "sim/rig.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <type_traits>
#include <numbers>

#include <fmt/format.h>

#include "core/config.hpp"
#include "core/yaml_reader.hpp"
#include "core/error.hpp"

namespace scanpipe::sim {
namespace {

Eigen::Isometry3d pose_from(const YamlReader& r, const YAML::Node& node, const std::string& path) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  if (!node) return T;
  r.check_keys(node, path, {"translation", "rotation_deg"});
  Eigen::Vector3d t = Eigen::Vector3d::Zero(), rdeg = Eigen::Vector3d::Zero();
  r.vec3(node, "translation", path, t);
  r.vec3(node, "rotation_deg", path, rdeg);  // rotations about x, then y, then z
  const double d = std::numbers::pi / 180;
  T.linear() = (Eigen::AngleAxisd(rdeg.z() * d, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(rdeg.y() * d, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(rdeg.x() * d, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = t;
  return T;
}

// A device's image size and pinhole: a named preset (its size and focal length) or the
// defaults, then width and height, the principal point at the image centre. Returns the
// preset's name ("" for none); throws naming the key when it is no preset.
struct Preset {
  const char* name;
  int width, height;
  double focal;  // pixels
};
std::string read_size(const YamlReader& r, const YAML::Node& node, const std::string& path, std::initializer_list<Preset> presets, int& width,
                      int& height, double& fx, double& fy, double& cx, double& cy) {
  std::string name;
  r.get(node, "preset", path, name);
  if (!name.empty()) {
    const auto* p = std::find_if(presets.begin(), presets.end(), [&](const Preset& q) { return name == q.name; });
    if (p == presets.end()) {
      std::string known;
      for (const auto& q : presets) known += (known.empty() ? "" : ", ") + std::string(q.name);
      throw Error(r.file, "key " + path + "preset", fmt::format("'{}' is not a preset ({})", name, known));
    }
    width = p->width;
    height = p->height;
    fx = fy = p->focal;
  }
  r.get(node, "width", path, width);
  r.get(node, "height", path, height);
  cx = (width - 1) / 2.0;
  cy = (height - 1) / 2.0;
  return name;
}
}  // namespace

static void read_capture_camera(const YamlReader& r, const YAML::Node& c, CameraSettings& s) {
  if (!c) return;
  const std::string p = "capture.camera.";
  r.check_keys(c, p, {"device", "pixel_format", "exposure_us", "gain", "frame_rate", "trigger", "region", "binning", "packet_size",
                      "packet_delay", "buffers", "frame_retention_ms", "timeout_ms", "retries"});
  r.get(c, "device", p, s.device);
  r.get(c, "pixel_format", p, s.pixel_format);
  r.get(c, "trigger", p, s.trigger);
  auto optional = [&](const char* key, auto& out) {
    if (!c[key]) return;
    typename std::remove_reference_t<decltype(out)>::value_type v{};
    r.get(c, key, p, v);
    out = v;
  };
  optional("exposure_us", s.exposure_us);
  optional("gain", s.gain);
  optional("frame_rate", s.frame_rate);
  optional("binning", s.binning);
  optional("packet_size", s.packet_size);
  optional("packet_delay", s.packet_delay);
  if (c["region"]) {
    std::vector<int> xywh;
    r.get(c, "region", p, xywh);
    if (xywh.size() != 4 || xywh[2] <= 0 || xywh[3] <= 0 || xywh[0] < 0 || xywh[1] < 0)
      throw Error(r.file, "key " + p + "region", "needs [x, y, width, height] with x, y >= 0 and a positive size");
    s.region = Region{xywh[0], xywh[1], xywh[2], xywh[3]};
  }
  r.get(c, "buffers", p, s.buffers);
  r.get(c, "frame_retention_ms", p, s.frame_retention_ms);
  r.get(c, "timeout_ms", p, s.timeout_ms);
  r.get(c, "retries", p, s.retries);
  if (s.device.empty()) throw Error(r.file, "key " + p + "device", "must not be empty (an id, a serial, an address, or sim)");
  if (s.buffers < 1 || s.buffers > 256) throw Error(r.file, "key " + p + "buffers", fmt::format("must be 1 to 256, got {}", s.buffers));
  if (s.retries < 0 || s.retries > 100) throw Error(r.file, "key " + p + "retries", fmt::format("must be 0 to 100, got {}", s.retries));
  r.positive(s.timeout_ms, p + "timeout_ms");
  r.positive(s.frame_retention_ms, p + "frame_retention_ms");
  if (s.exposure_us) r.positive(*s.exposure_us, p + "exposure_us");
  if (s.frame_rate) r.positive(*s.frame_rate, p + "frame_rate");
  if (s.gain && *s.gain < 0) throw Error(r.file, "key " + p + "gain", fmt::format("must not be negative, got {}", *s.gain));
  if (s.binning && *s.binning < 1) throw Error(r.file, "key " + p + "binning", fmt::format("must be at least 1, got {}", *s.binning));
  if (s.packet_size && *s.packet_size < 64) throw Error(r.file, "key " + p + "packet_size", fmt::format("must be at least 64 bytes, got {}", *s.packet_size));
  if (s.packet_delay && *s.packet_delay < 0) throw Error(r.file, "key " + p + "packet_delay", "must not be negative");
}

static void read_capture(const YamlReader& r, const YAML::Node& node, CaptureSpec& spec) {
  if (!node) return;
  r.check_keys(node, "capture.", {"camera", "projector"});
  read_capture_camera(r, node["camera"], spec.camera);
  if (const YAML::Node pj = node["projector"]) {
    const std::string p = "capture.projector.";
    auto& s = spec.projector;
    r.check_keys(pj, p, {"kind", "display", "screen_x", "screen_y", "settle_ms", "exposure_us", "period_us"});
    r.get(pj, "display", p, s.display);
    for (auto [k, v] : {std::pair{"screen_x", &s.screen_x}, {"screen_y", &s.screen_y}}) r.get(pj, k, p, *v);
    for (auto [k, v] : {std::pair{"settle_ms", &s.settle_ms}, {"exposure_us", &s.exposure_us}, {"period_us", &s.period_us}}) r.get(pj, k, p, *v);
    r.get(pj, "kind", p, s.kind);
    if (s.kind != "sim" && s.kind != "window" && s.kind != "dlpc350")
      throw Error(r.file, "key " + p + "kind", fmt::format("'{}' is none of sim, window, dlpc350", s.kind));
    if (s.settle_ms < 0) throw Error(r.file, "key " + p + "settle_ms", "must not be negative");
    r.positive(s.exposure_us, p + "exposure_us");
    r.positive(s.period_us, p + "period_us");
  }
  if ((spec.camera.device == "sim") != (spec.projector.kind == "sim"))
    throw Error(r.file, "key capture", "the simulator's camera (device: sim) goes with the simulator's projector (kind: sim) and only with it");
}

static Rig rig_from_yaml(const YAML::Node& root, const std::string& path);

Rig load_rig(const std::string& path) { return rig_from_yaml(load_yaml_file(path), path); }

Rig parse_rig(std::string_view text, const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::Load(std::string(text));
  } catch (const YAML::Exception& e) {
    throw Error(path, fmt::format("line {}", e.mark.line + 1), e.msg);
  }
  return rig_from_yaml(root, path);
}

static Rig rig_from_yaml(const YAML::Node& root, const std::string& path) {
  if (!root.IsMap()) throw Error(path, "line 1", "a rig file must be a map of keys (camera:, projector:, ...)");
  const YamlReader r{path};
  Rig rig;
  r.check_keys(root, "", {"camera", "projector", "turntable", "views", "noise", "scene", "patterns", "capture"});
  if (auto c = root["camera"]) {
    r.check_keys(c, "camera.", {"preset", "width", "height", "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "bit_depth", "exposure", "gain",
                         "pixel_size", "focal_length"});
    auto& m = rig.camera;
    // Common machine-vision sensors; the default is the first.
    const CameraModel defaults;
    if (read_size(r, c, "camera.", {{"1280x1024", defaults.width, defaults.height, defaults.fx}, {"1920x1200", 1920, 1200, 4500}}, m.width,
                  m.height, m.fx, m.fy, m.cx, m.cy) == "1920x1200")
      m.pixel_size = 5.86;  // a 1/1.2" sensor
    for (auto [k, v] : {std::pair{"fx", &m.fx}, {"fy", &m.fy}, {"cx", &m.cx}, {"cy", &m.cy}, {"k1", &m.k1}, {"k2", &m.k2},
                        {"p1", &m.p1}, {"p2", &m.p2}, {"k3", &m.k3}, {"exposure", &m.exposure}, {"gain", &m.gain}})
      r.get(c, k, "camera.", *v);
    // A lens and a sensor instead of focal lengths in pixels: f = focal_length / pixel_size.
    r.get(c, "pixel_size", "camera.", m.pixel_size);
    r.positive(m.pixel_size, "camera.pixel_size");
    if (c["focal_length"]) {
      if (c["fx"] || c["fy"]) throw Error(path, "key camera.focal_length", "give fx/fy in pixels or focal_length (mm), not both");
      double focal_length = 0;
      r.get(c, "focal_length", "camera.", focal_length);
      r.positive(focal_length, "camera.focal_length");
      m.fx = m.fy = focal_length / (m.pixel_size * 1e-3);
    }
    r.get(c, "bit_depth", "camera.", m.bit_depth);
    if (m.bit_depth != 8 && m.bit_depth != 12 && m.bit_depth != 16)
      throw Error(path, "key camera.bit_depth", fmt::format("must be 8, 12 or 16, got {}", m.bit_depth));
    if (m.width < 8 || m.height < 8) throw Error(path, "key camera.width", "image too small");
    r.positive(m.fx, "camera.fx");
    r.positive(m.fy, "camera.fy");
    r.positive(m.exposure, "camera.exposure");
  }
  if (auto p = root["projector"]) {
    r.check_keys(p, "projector.", {"preset", "width", "height", "fx", "fy", "cx", "cy", "pose", "gamma", "black", "white", "focus_distance", "defocus"});
    auto& m = rig.projector;
    // Common DLP engines; the default is the first.
    const ProjectorModel defaults;
    read_size(r, p, "projector.", {{"1280x800", defaults.width, defaults.height, defaults.fx}, {"912x1140", 912, 1140, 1600}}, m.width,
              m.height, m.fx, m.fy, m.cx, m.cy);
    for (auto [k, v] : {std::pair{"fx", &m.fx}, {"fy", &m.fy}, {"cx", &m.cx}, {"cy", &m.cy}, {"gamma", &m.gamma}, {"black", &m.black},
                        {"white", &m.white}, {"focus_distance", &m.focus_distance}, {"defocus", &m.defocus}})
      r.get(p, k, "projector.", *v);
    m.camera_from_projector = pose_from(r, p["pose"], "projector.pose.");
    r.positive(m.fx, "projector.fx");
    r.positive(m.gamma, "projector.gamma");
    if (!(m.white > m.black)) throw Error(path, "key projector.white", "must exceed projector.black");
  }
  if (auto t = root["turntable"]) {
    r.check_keys(t, "turntable.", {"axis_point", "axis_direction", "angles_deg"});
    r.vec3(t, "axis_point", "turntable.", rig.turntable.axis_point);
    r.vec3(t, "axis_direction", "turntable.", rig.turntable.axis_direction);
    r.get(t, "angles_deg", "turntable.", rig.turntable.angles_deg);
    if (rig.turntable.angles_deg.empty()) throw Error(path, "key turntable.angles_deg", "needs at least one angle");
    if (!(rig.turntable.axis_direction.norm() > 0)) throw Error(path, "key turntable.axis_direction", "must not be zero");
  }
  if (auto v = root["views"]) {
    if (!v.IsSequence() || v.size() == 0)
      throw Error(path, fmt::format("line {}", v.Mark().line + 1), "key views: needs a list of poses");
    for (std::size_t i = 0; i < v.size(); ++i)
      rig.free_views.camera_from_mesh.push_back(pose_from(r, v[i], fmt::format("views[{}].", i)));
  }
  if (auto n = root["noise"]) {
    r.check_keys(n, "noise.", {"read_sigma", "shot", "ambient", "seed"});
    r.get(n, "read_sigma", "noise.", rig.noise.read_sigma);
    r.get(n, "shot", "noise.", rig.noise.shot);
    r.get(n, "ambient", "noise.", rig.noise.ambient);
    r.get(n, "seed", "noise.", rig.noise.seed);
    if (rig.noise.read_sigma < 0 || rig.noise.shot < 0 || rig.noise.ambient < 0)
      throw Error(path, "key noise", "read_sigma, shot and ambient must not be negative");
  }
  if (auto s = root["scene"]) {
    r.check_keys(s, "scene.", {"mesh", "albedo", "albedo_texture", "checker", "scale", "pose"});
    r.get(s, "checker", "scene.", rig.scene.checker);
    r.get(s, "mesh", "scene.", rig.scene.mesh);
    r.get(s, "albedo", "scene.", rig.scene.albedo);
    r.get(s, "albedo_texture", "scene.", rig.scene.albedo_texture);
    r.get(s, "scale", "scene.", rig.scene.scale);
    rig.scene.turntable_from_mesh = pose_from(r, s["pose"], "scene.pose.");
    r.positive(rig.scene.scale, "scene.scale");
    if (rig.scene.mesh.rfind("builtin:", 0) != 0 && std::filesystem::path(rig.scene.mesh).is_relative())
      rig.scene.mesh = (std::filesystem::path(path).parent_path() / rig.scene.mesh).string();
  }
  read_pattern_set(r, root["patterns"], "patterns.", rig.patterns);
  read_capture(r, root["capture"], rig.capture);
  rig.patterns.width = rig.projector.width;
  rig.patterns.height = rig.projector.height;
  try {
    validate(rig.patterns);
  } catch (const Error& e) {
    throw Error(path, "key " + e.where(), e.problem());
  }
  return rig;
}

std::string default_rig_path() {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec)
    for (const char* rel : {"../../config/sim.yaml", "../share/scanpipe/config/sim.yaml", "../config/sim.yaml"}) {
      const fs::path p = (exe.parent_path() / rel).lexically_normal();
      if (fs::is_regular_file(p, ec)) return p.string();
    }
  return SCANPIPE_SOURCE_CONFIG "/sim.yaml";
}

void set_turntable_run(Rig& rig, int views) {
  if (views < 1 || views > 3600) throw Error("", "turntable", fmt::format("{} views: give 1 to 3600", views));
  if (!rig.free_views.camera_from_mesh.empty()) throw Error("", "turntable", "the rig places its views freely (views:), not on the turntable");
  rig.turntable.angles_deg.clear();
  for (int v = 0; v < views; ++v) rig.turntable.angles_deg.push_back(360.0 * v / views);
}

std::size_t view_count(const Rig& rig) {
  return rig.free_views.camera_from_mesh.empty() ? rig.turntable.angles_deg.size() : rig.free_views.camera_from_mesh.size();
}

Eigen::Isometry3d view_pose(const Rig& rig, std::size_t view) {
  if (!rig.free_views.camera_from_mesh.empty()) return rig.free_views.camera_from_mesh.at(view);
  const auto& t = rig.turntable;
  const double a = t.angles_deg.at(view) * std::numbers::pi / 180;
  Eigen::Isometry3d spin = Eigen::Isometry3d::Identity();
  spin.translation() = t.axis_point;
  spin.linear() = Eigen::AngleAxisd(a, t.axis_direction.normalized()).toRotationMatrix();
  // The mesh sits on the table at the axis point; the table turns about its axis.
  return spin * rig.scene.turntable_from_mesh;
}

}  // namespace scanpipe::sim
