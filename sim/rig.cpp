#include "sim/rig.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <type_traits>
#include <numbers>

#include <fmt/format.h>

#include "core/config.hpp"
#include "core/error.hpp"

namespace scanpipe::sim {
namespace {

template <typename T>
bool all_finite(const T& v) {
  if constexpr (std::is_floating_point_v<T>) return std::isfinite(v);
  else if constexpr (requires { v.begin(); } && !std::is_same_v<T, std::string>) {
    for (const auto& x : v)
      if (!all_finite(x)) return false;
    return true;
  } else return true;
}

// Typed reads that name the key (and its line) on every problem.
struct Reader {
  std::string file;
  template <typename T>
  void get(const YAML::Node& node, const std::string& key, const std::string& path, T& out) const {
    const YAML::Node v = node[key];
    if (!v) return;  // keep the default
    try {
      out = v.as<T>();
    } catch (const YAML::Exception&) {
      throw Error(file, fmt::format("line {}", v.Mark().line + 1), fmt::format("key {}: '{}' is not a valid value", path + key, YAML::Dump(v)));
    }
    if (!all_finite(out))
      throw Error(file, fmt::format("line {}", v.Mark().line + 1), fmt::format("key {}: '{}' is not a finite number", path + key, YAML::Dump(v)));
  }
  void vec3(const YAML::Node& node, const std::string& key, const std::string& path, Eigen::Vector3d& out) const {
    const YAML::Node v = node[key];
    if (!v) return;
    if (!v.IsSequence() || v.size() != 3)
      throw Error(file, fmt::format("line {}", v.Mark().line + 1), fmt::format("key {}: needs [x, y, z]", path + key));
    std::vector<double> xyz;
    get(node, key, path, xyz);
    out = {xyz[0], xyz[1], xyz[2]};
  }
  void check_keys(const YAML::Node& node, const std::string& path, std::initializer_list<const char*> known) const {
    if (!node) return;
    if (!node.IsMap()) throw Error(file, fmt::format("line {}", node.Mark().line + 1), fmt::format("key {}: must be a map", path.empty() ? "(top)" : path.substr(0, path.size() - 1)));
    check_unique_keys(node, path.empty() ? "" : path.substr(0, path.size() - 1), file);
    for (const auto& kv : node) {
      const std::string k = kv.first.Scalar();
      if (std::find_if(known.begin(), known.end(), [&](const char* n) { return k == n; }) == known.end())
        throw Error(file, fmt::format("line {}", kv.first.Mark().line + 1), fmt::format("key {}{}: unknown", path, k));
    }
  }
  void positive(double v, const std::string& key) const {
    if (!(v > 0)) throw Error(file, "key " + key, fmt::format("must be positive, got {}", v));
  }
};

Eigen::Isometry3d pose_from(const Reader& r, const YAML::Node& node, const std::string& path) {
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
std::string read_size(const Reader& r, const YAML::Node& node, const std::string& path, std::initializer_list<Preset> presets, int& width,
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
  const Reader r{path};
  Rig rig;
  r.check_keys(root, "", {"camera", "projector", "turntable", "views", "noise", "scene", "patterns"});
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
  if (auto p = root["patterns"]) {
    r.check_keys(p, "patterns.", {"gray_columns", "gray_rows", "inverse", "phase_steps", "phase_period", "phase_rows", "heterodyne_periods"});
    auto& s = rig.patterns;
    r.get(p, "gray_columns", "patterns.", s.gray_columns);
    r.get(p, "gray_rows", "patterns.", s.gray_rows);
    r.get(p, "inverse", "patterns.", s.inverse);
    r.get(p, "phase_steps", "patterns.", s.phase_steps);
    r.get(p, "phase_period", "patterns.", s.phase_period);
    r.get(p, "phase_rows", "patterns.", s.phase_rows);
    r.get(p, "heterodyne_periods", "patterns.", s.heterodyne_periods);
  }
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
