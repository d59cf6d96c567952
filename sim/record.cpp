#include "sim/record.hpp"

#include <chrono>
#include <filesystem>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/io.hpp"
#include "core/stopwatch.hpp"

namespace scanpipe::sim {

Manifest rig_manifest(const Rig& rig) {
  Manifest m;
  const auto& c = rig.camera;
  const auto& p = rig.projector;
  m.bit_depth = c.bit_depth;
  m.camera = calibration(c);
  m.projector.width = p.width;
  m.projector.height = p.height;
  m.projector.K << p.fx, 0, p.cx, 0, p.fy, p.cy, 0, 0, 1;
  const Eigen::Isometry3d proj_from_cam = p.camera_from_projector.inverse();
  m.R = proj_from_cam.linear();
  m.T = proj_from_cam.translation();
  m.patterns = rig.patterns;
  m.seed = rig.noise.seed;
  return m;
}

PointCloud truth_cloud(const ViewGeometry& g) {
  PointCloud c;
  c.width = g.width;
  c.height = g.height;
  ScalarField pu{"proj_u", ScalarType::Float32, {}}, pv{"proj_v", ScalarType::Float32, {}}, lit{"lit", ScalarType::UInt8, {}};
  for (std::size_t k = 0; k < g.centre.size(); ++k) {
    const Sample& s = g.centre[k];
    if (!s.hit) continue;
    c.positions.push_back(s.point.cast<double>());
    c.normals.push_back(s.normal.cast<double>());
    c.pixels.emplace_back(static_cast<int>(k % static_cast<std::size_t>(g.width)), static_cast<int>(k / static_cast<std::size_t>(g.width)));
    pu.values.push_back(s.projector.x());
    pv.values.push_back(s.projector.y());
    lit.values.push_back(s.lit ? 1 : 0);
  }
  c.extras = {pu, pv, lit};
  return c;
}

Manifest render_recording(const Renderer& ren, const std::string& dir, const Progress& progress, FrameFormat format) {
  namespace fs = std::filesystem;
  const Rig& rig = ren.rig();
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw Error(dir, "", "cannot create the recording folder");
  Manifest m = rig_manifest(rig);
  write_mesh((fs::path(dir) / "scene.ply").string(), ren.scene());
  m.scene = "scene.ply";
  const auto frames = pattern_frames(rig.patterns);
  const auto& c = rig.camera;
  const auto t0 = SteadyClock::now();
  const std::size_t views = view_count(rig);
  ViewGeometry g;
  for (std::size_t v = 0; v < views; ++v) {
    const std::string vdir = fmt::format("view_{:03}", v);
    fs::create_directories(fs::path(dir) / vdir);
    ren.geometry(v, g);
    RecordedView rv;
    rv.id = static_cast<int>(v);
    rv.turntable_deg = rig.free_views.camera_from_mesh.empty() ? rig.turntable.angles_deg[v] : 0.0;
    rv.pose = g.pose.matrix();
    std::vector<std::uint16_t> img;
    for (std::size_t f = 0; f < frames.size(); ++f) {
      ren.shade(g, frames[f], v, f, img);
      const std::string file = fmt::format("{}/frame_{:03}{}", vdir, f, extension(format));
      write_frame((fs::path(dir) / file).string(), img, c.width, c.height, c.bit_depth);
      rv.frames.push_back({file, frame_name(frames[f]), c.exposure,
                           seconds_since(t0)});
      report(progress, "render", (static_cast<double>(v) + static_cast<double>(f + 1) / static_cast<double>(frames.size())) / static_cast<double>(views));
    }
    rv.truth = vdir + "/truth.ply";
    write_cloud((fs::path(dir) / rv.truth).string(), truth_cloud(g));
    std::vector<std::uint16_t> mask(g.centre.size());
    for (std::size_t k = 0; k < mask.size(); ++k) mask[k] = g.centre[k].hit ? (g.centre[k].lit ? 255 : 128) : 0;
    rv.mask = vdir + "/mask.png";
    write_frame((fs::path(dir) / rv.mask).string(), mask, c.width, c.height, 8);
    m.views.push_back(std::move(rv));
  }
  write_manifest(dir, m);
  return m;
}

}  // namespace scanpipe::sim
