#include "sim/render.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/camera_model.hpp"
#include "core/io.hpp"
#include "core/random.hpp"

namespace scanpipe::sim {

Mesh builtin_part() {
  // A height field h(x, y) over the plate, facing -z (toward the camera); the through-hole
  // drops its triangles, leaving an open border.
  const double w = 100, d = 70, step = 0.35;
  auto inside = [](double x, double y, double cx, double cy, double r) { return (x - cx) * (x - cx) + (y - cy) * (y - cy) < r * r; };
  auto height = [&](double x, double y) {
    double h = 10;                                                   // base plate
    if (x > -40 && x < -10 && y > -25 && y < 5) h += 8;              // block: flat top, sharp edges
    if (x >= 0 && y > -25 && y < 25) {                               // fillet up to a shelf
      const double t = std::clamp(x / 20, 0.0, 1.0);
      if (x < 40) h += 6 * (0.5 - 0.5 * std::cos(std::numbers::pi * t));
    }
    if (inside(x, y, -25, 20, 6)) h -= 5;                            // blind bore
    return h;
  };
  const int nx = static_cast<int>(w / step) + 1, ny = static_cast<int>(d / step) + 1;
  Mesh m;
  m.vertices.storage.position = ScalarType::Float32;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const double x = -w / 2 + i * step, y = -d / 2 + j * step;
      m.vertices.positions.emplace_back(x, y, -height(x, y));
    }
  auto id = [&](int i, int j) { return static_cast<std::uint32_t>(j * nx + i); };
  for (int j = 0; j + 1 < ny; ++j)
    for (int i = 0; i + 1 < nx; ++i) {
      const double cx = -w / 2 + (i + 0.5) * step, cy = -d / 2 + (j + 0.5) * step;
      if (inside(cx, cy, 30, 15, 5)) continue;  // through-hole
      m.triangles.push_back({id(i, j), id(i + 1, j), id(i, j + 1)});
      m.triangles.push_back({id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  return m;
}

Mesh builtin_board(int columns, int rows, double square) {
  // A white margin of one square around the pattern, so the outer corners are detectable.
  const double hw = (columns / 2.0 + 1) * square, hh = (rows / 2.0 + 1) * square;
  Mesh m;
  m.vertices.positions = {{-hw, -hh, 0}, {hw, -hh, 0}, {hw, hh, 0}, {-hw, hh, 0}};
  m.triangles = {{0, 1, 2}, {0, 2, 3}};
  return m;
}

Mesh load_scene(const Rig& rig) {
  const std::string& name = rig.scene.mesh;
  if (name.rfind("builtin:", 0) == 0 && name != "builtin:part" && name != "builtin:board")
    throw Error("", "scene.mesh", fmt::format("unknown built-in scene '{}' (there are builtin:part and builtin:board)", name));
  Mesh m = name == "builtin:part" ? builtin_part() : name == "builtin:board" ? builtin_board() : read_mesh(name);
  for (auto& p : m.vertices.positions) p *= rig.scene.scale;
  return m;
}

DeviceCalibration calibration(const CameraModel& c) {
  DeviceCalibration d;
  d.width = c.width;
  d.height = c.height;
  d.K << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1;
  d.distortion = {c.k1, c.k2, c.p1, c.p2, c.k3};
  return d;
}

Eigen::Vector3d pixel_ray(const CameraModel& c, double u, double v) { return undistort_ray(calibration(c), u, v); }

Eigen::Vector2d project_point(const CameraModel& c, const Eigen::Vector3d& p) { return project_distorted(calibration(c), p); }

namespace {
// A z-buffer of triangle ids over a pinhole image (ideal, undistorted coordinates).
struct IdBuffer {
  int w = 0, h = 0;
  double u0 = 0, v0 = 0;  // ideal pixel coordinate of buffer pixel (0, 0)
  std::vector<std::int32_t> id;
  std::vector<float> inv_z;
  std::int32_t at(int i, int j) const { return i < 0 || j < 0 || i >= w || j >= h ? -1 : id[static_cast<std::size_t>(j) * w + i]; }
};

// Rasterizes triangles (vertices in the device frame) through a pinhole f, c.
void rasterize(IdBuffer& b, const std::vector<Eigen::Vector3d>& verts, const std::vector<std::array<std::uint32_t, 3>>& tris,
               double fx, double fy, double cx, double cy) {
  b.id.assign(static_cast<std::size_t>(b.w) * b.h, -1);
  b.inv_z.assign(static_cast<std::size_t>(b.w) * b.h, 0.0f);
  for (std::size_t t = 0; t < tris.size(); ++t) {
    Eigen::Vector2d q[3];
    double iz[3];
    bool ok = true;
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d& p = verts[tris[t][k]];
      if (p.z() < 1.0) ok = false;
      iz[k] = 1.0 / p.z();
      q[k] = {fx * p.x() * iz[k] + cx - b.u0, fy * p.y() * iz[k] + cy - b.v0};
    }
    if (!ok) continue;
    const double area = (q[1] - q[0]).x() * (q[2] - q[0]).y() - (q[1] - q[0]).y() * (q[2] - q[0]).x();
    if (std::abs(area) < 1e-12) continue;
    const int i0 = std::max(0, static_cast<int>(std::floor(std::min({q[0].x(), q[1].x(), q[2].x()}))));
    const int i1 = std::min(b.w - 1, static_cast<int>(std::ceil(std::max({q[0].x(), q[1].x(), q[2].x()}))));
    const int j0 = std::max(0, static_cast<int>(std::floor(std::min({q[0].y(), q[1].y(), q[2].y()}))));
    const int j1 = std::min(b.h - 1, static_cast<int>(std::ceil(std::max({q[0].y(), q[1].y(), q[2].y()}))));
    for (int j = j0; j <= j1; ++j)
      for (int i = i0; i <= i1; ++i) {
        const Eigen::Vector2d s(i, j);
        auto edge = [&](const Eigen::Vector2d& a, const Eigen::Vector2d& c2) {
          return ((c2 - a).x() * (s - a).y() - (c2 - a).y() * (s - a).x()) / area;
        };
        const double w0 = edge(q[1], q[2]), w1 = edge(q[2], q[0]), w2 = edge(q[0], q[1]);
        if (w0 < 0 || w1 < 0 || w2 < 0) continue;
        const float z = static_cast<float>(w0 * iz[0] + w1 * iz[1] + w2 * iz[2]);  // 1/z is linear on the screen
        const std::size_t k = static_cast<std::size_t>(j) * b.w + i;
        if (z > b.inv_z[k]) {
          b.inv_z[k] = z;
          b.id[k] = static_cast<std::int32_t>(t);
        }
      }
  }
}

std::vector<Eigen::Vector3d> transformed(const std::vector<Eigen::Vector3d>& v, const Eigen::Isometry3d& T) {
  std::vector<Eigen::Vector3d> out(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) out[i] = T * v[i];
  return out;
}

// Möller-Trumbore from the origin along `dir`; t > 0 on a hit.
bool intersect(const Eigen::Vector3d& dir, const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, double& t,
               double* bu = nullptr, double* bv = nullptr) {
  const Eigen::Vector3d e1 = b - a, e2 = c - a;
  const Eigen::Vector3d pv = dir.cross(e2);
  const double det = e1.dot(pv);
  if (std::abs(det) < 1e-15) return false;
  const double inv = 1.0 / det;
  const Eigen::Vector3d tv = -a;
  const double u = tv.dot(pv) * inv;
  if (u < -1e-9 || u > 1 + 1e-9) return false;
  const Eigen::Vector3d qv = tv.cross(e1);
  const double v = dir.dot(qv) * inv;
  if (v < -1e-9 || u + v > 1 + 1e-9) return false;
  t = e2.dot(qv) * inv;
  if (bu) *bu = u;
  if (bv) *bv = v;
  return t > 0;
}
}  // namespace

struct Renderer::Scratch {
  std::mutex mutex;
  IdBuffer camera, projector;
};

Renderer::~Renderer() = default;

Renderer::Renderer(const Rig& rig, Mesh scene)
    : rig_(rig), scene_(std::move(scene)), camera_(calibration(rig.camera)), scratch_(std::make_unique<Scratch>()) {
  const auto& c = rig_.camera;
  rays_.resize(static_cast<std::size_t>(c.width) * c.height);
  for (int v = 0; v < c.height; ++v)
    for (int u = 0; u < c.width; ++u) rays_[static_cast<std::size_t>(v) * c.width + u] = undistort_ray(camera_, u, v);
}

ViewGeometry Renderer::geometry(std::size_t view) const {
  ViewGeometry g;
  geometry(view, g);
  return g;
}

void Renderer::geometry(std::size_t view, ViewGeometry& g) const {
  const auto& cam = rig_.camera;
  const auto& pr = rig_.projector;
  std::lock_guard lock(scratch_->mutex);
  IdBuffer& cb = scratch_->camera;
  IdBuffer& pb = scratch_->projector;
  g.edge_pixel.clear();
  g.edge_samples.clear();
  g.width = cam.width;
  g.height = cam.height;
  g.pose = view_pose(rig_, view);
  const auto verts = transformed(scene_.vertices.positions, g.pose);
  const auto& tris = scene_.triangles;

  // Camera id buffer over the ideal image that the distorted pixels look through.
  double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
  for (const auto& r : rays_) {
    umin = std::min(umin, cam.fx * r.x() + cam.cx);
    umax = std::max(umax, cam.fx * r.x() + cam.cx);
    vmin = std::min(vmin, cam.fy * r.y() + cam.cy);
    vmax = std::max(vmax, cam.fy * r.y() + cam.cy);
  }
  cb.u0 = std::floor(umin) - 2;
  cb.v0 = std::floor(vmin) - 2;
  cb.w = static_cast<int>(std::ceil(umax - cb.u0)) + 3;
  cb.h = static_cast<int>(std::ceil(vmax - cb.v0)) + 3;
  rasterize(cb, verts, tris, cam.fx, cam.fy, cam.cx, cam.cy);

  // Projector depth buffer for shadows.
  const Eigen::Isometry3d proj_from_cam = pr.camera_from_projector.inverse();
  const auto pverts = transformed(verts, proj_from_cam);
  pb.w = pr.width;
  pb.h = pr.height;
  rasterize(pb, pverts, tris, pr.fx, pr.fy, pr.cx, pr.cy);
  const Eigen::Vector3d proj_centre = pr.camera_from_projector.translation();
  const Eigen::Isometry3d mesh_from_cam = g.pose.inverse();

  auto sample = [&](const Eigen::Vector3d& ray) {
    Sample s;
    const double ui = cam.fx * ray.x() + cam.cx - cb.u0, vi = cam.fy * ray.y() + cam.cy - cb.v0;
    const int i = static_cast<int>(std::lround(ui)), j = static_cast<int>(std::lround(vi));
    double best = std::numeric_limits<double>::infinity();
    std::int32_t tri = -1;
    double bu = 0, bv = 0;
    auto test = [&](std::int32_t t) {
      if (t < 0) return;
      double tt, u1, v1;
      const auto& f = tris[static_cast<std::size_t>(t)];
      if (intersect(ray, verts[f[0]], verts[f[1]], verts[f[2]], tt, &u1, &v1) && tt < best) {
        best = tt;
        tri = t;
        bu = u1;
        bv = v1;
      }
    };
    // The triangle the rasterizer put under the ray nearly always holds its hit; only when
    // it does not (the ray passes a triangle edge) are the 3 x 3 neighbours tried.
    const std::int32_t centre_id = cb.at(i, j);
    test(centre_id);
    if (tri < 0)
      for (int dj = -1; dj <= 1; ++dj)
        for (int di = -1; di <= 1; ++di)
          if (di || dj) test(cb.at(i + di, j + dj));
    if (tri < 0) return s;
    const auto& f = tris[static_cast<std::size_t>(tri)];
    const Eigen::Vector3d p = best * ray;
    Eigen::Vector3d n = (verts[f[1]] - verts[f[0]]).cross(verts[f[2]] - verts[f[0]]).normalized();
    if (n.dot(-p) < 0) n = -n;
    s.hit = true;
    s.point = p.cast<float>();
    s.normal = n.cast<float>();
    const Eigen::Vector3d pp = proj_from_cam * p;
    const double up = pr.fx * pp.x() / pp.z() + pr.cx, vp = pr.fy * pp.y() / pp.z() + pr.cy;
    s.projector = Eigen::Vector2f(static_cast<float>(up), static_cast<float>(vp));
    const int pi = static_cast<int>(std::lround(up)), pj = static_cast<int>(std::lround(vp));
    if (pi >= 0 && pj >= 0 && pi < pr.width && pj < pr.height) {
      // Lit when nothing lies in front of it as the projector sees it (0.5 mm bias).
      float nearest = 0;
      for (int dj = -1; dj <= 1; ++dj)
        for (int di = -1; di <= 1; ++di) {
          const int x = std::clamp(pi + di, 0, pr.width - 1), y = std::clamp(pj + dj, 0, pr.height - 1);
          nearest = std::max(nearest, pb.inv_z[static_cast<std::size_t>(y) * pr.width + x]);
        }
      s.lit = nearest > 0 && pp.z() <= 1.0 / nearest + 0.5 + 2e-3 * pp.z();
    }
    const Eigen::Vector3d l = (proj_centre - p).normalized();
    s.lambert = static_cast<float>(std::max(0.0, n.dot(l)));
    const Eigen::Vector3d m = mesh_from_cam * p;
    const double tex = rig_.scene.albedo_texture;
    double albedo = rig_.scene.albedo;
    const auto& colors = scene_.vertices.colors;
    if (!colors.empty()) {  // per-vertex albedo: the colour's luminance, interpolated
      auto lum = [&](std::uint32_t i) { return (0.2126 * colors[i][0] + 0.7152 * colors[i][1] + 0.0722 * colors[i][2]) / 255.0; };
      albedo = (1 - bu - bv) * lum(f[0]) + bu * lum(f[1]) + bv * lum(f[2]);
    }
    const double sq = rig_.scene.checker;
    if (sq > 0) {  // black squares of the board: 10 x 8 squares centred on the origin
      const int i = static_cast<int>(std::floor(m.x() / sq + 5)), j = static_cast<int>(std::floor(m.y() / sq + 4));
      if (i >= 0 && i < 10 && j >= 0 && j < 8 && (i + j) % 2 == 0) albedo *= 0.15;
    }
    s.albedo = static_cast<float>(albedo * (1 + tex * std::sin(2 * std::numbers::pi * m.x() / 23) * std::sin(2 * std::numbers::pi * m.y() / 17)));
    if (pr.defocus > 0 && pr.focus_distance > 0) s.blur = static_cast<float>(pr.defocus * std::abs(pp.z() - pr.focus_distance));
    return s;
  };

  g.centre.resize(rays_.size());  // reused memory when `g` held a view
  const long n = static_cast<long>(rays_.size());
#pragma omp parallel for schedule(dynamic, 4096)
  for (long k = 0; k < n; ++k) g.centre[static_cast<std::size_t>(k)] = sample(rays_[static_cast<std::size_t>(k)]);

  // Silhouettes and occlusion steps: where a neighbour differs in hit or depth by > 1 mm
  // (tested on a compact depth image: -1 where no surface).
  const int W = cam.width, H = cam.height;
  std::vector<float> depth(g.centre.size());
  for (std::size_t k = 0; k < depth.size(); ++k) depth[k] = g.centre[k].hit ? g.centre[k].point.z() : -1.0f;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const float z = depth[static_cast<std::size_t>(v) * W + u];
      bool edge = false;
      for (int dv = -1; dv <= 1 && !edge; ++dv) {
        const int y = v + dv;
        if (y < 0 || y >= H) continue;
        for (int du = -1; du <= 1 && !edge; ++du) {
          const int x = u + du;
          if (x < 0 || x >= W) continue;
          const float t = depth[static_cast<std::size_t>(y) * W + x];
          edge = (t < 0) != (z < 0) || (z >= 0 && std::abs(t - z) > 1.0f);
        }
      }
      if (!edge) continue;
      g.edge_pixel.push_back(static_cast<std::uint32_t>(v * W + u));
      for (double dv : {-0.25, 0.25})
        for (double du : {-0.25, 0.25}) g.edge_samples.push_back(sample(undistort_ray(camera_, u + du, v + dv)));
    }
  // The per-view part of shading, once for all frames.
  const auto& ps = rig_.patterns;
  const double ambient = rig_.noise.ambient;
  g.term_of.assign(g.centre.size(), -1);
  std::size_t hits = 0;
  for (std::size_t k = 0; k < g.centre.size(); ++k)
    if (g.centre[k].hit) g.term_of[k] = static_cast<std::int32_t>(hits++);
  g.terms.resize(hits + g.edge_samples.size());
  std::vector<const Sample*> of_term(g.terms.size());
  for (std::size_t k = 0; k < g.centre.size(); ++k)
    if (g.term_of[k] >= 0) of_term[static_cast<std::size_t>(g.term_of[k])] = &g.centre[k];
  for (std::size_t e = 0; e < g.edge_samples.size(); ++e) of_term[hits + e] = &g.edge_samples[e];
  const long nt = static_cast<long>(g.terms.size());
#pragma omp parallel for schedule(static)
  for (long k = 0; k < nt; ++k) {
    const Sample& s = *of_term[static_cast<std::size_t>(k)];
    ShadeTerm& t = g.terms[static_cast<std::size_t>(k)];
    t = ShadeTerm{};
    if (!s.hit) continue;
    t.base = static_cast<float>(s.albedo * ambient);
    t.gain = s.lit ? s.albedo * s.lambert : 0.0f;
    t.u = s.projector.x() + 0.5f;
    t.v = s.projector.y() + 0.5f;
    t.blur = s.blur > 0.05f ? s.blur : 0.0f;
    if (ps.phase_steps > 0) {
      const double w = 2 * std::numbers::pi / ps.phase_period;
      t.cu = static_cast<float>(std::cos(w * t.u));
      t.su = static_cast<float>(std::sin(w * t.u));
      t.cv = static_cast<float>(std::cos(w * t.v));
      t.sv = static_cast<float>(std::sin(w * t.v));
      t.att_u = t.att_v = static_cast<float>(std::exp(-2 * std::pow(std::numbers::pi * t.blur / ps.phase_period, 2)));
    }
  }
}

namespace {
// Standard normal deviates by inverting the CDF at the table's midpoints: a draw is one
// look-up by a random index, the same values on every machine. 4096 quantiles (16 KiB,
// in L1 cache) are plenty for sensor noise that is then quantized to gray levels.
constexpr std::size_t kNormalTable = 1 << 12;
const std::vector<float>& normal_table() {
  static const std::vector<float> t = [] {
    std::vector<float> v(kNormalTable);
    for (std::size_t i = 0; i < kNormalTable; ++i) {
      const double p = (static_cast<double>(i) + 0.5) / kNormalTable;
      double x = 0, lo = -9, hi = 9;
      for (int it = 0; it < 60; ++it) {  // bisection on erf: simple and exact to 1e-15
        x = 0.5 * (lo + hi);
        if (0.5 * std::erfc(-x / std::sqrt(2.0)) < p) lo = x; else hi = x;
      }
      v[i] = static_cast<float>(x);
    }
    return v;
  }();
  return t;
}
}  // namespace

std::vector<std::uint16_t> Renderer::shade(const ViewGeometry& g, const PatternFrame& frame, std::size_t view,
                                           std::size_t frame_index) const {
  std::vector<std::uint16_t> img;
  shade(g, frame, view, frame_index, img);
  return img;
}

void Renderer::shade(const ViewGeometry& g, const PatternFrame& frame, std::size_t view, std::size_t frame_index,
                     std::vector<std::uint16_t>& img) const {
  const auto& ps = rig_.patterns;
  const FrameKind kind = frame.kind;
  const bool gray_u = kind == FrameKind::GrayColumn || kind == FrameKind::GrayColumnInverse;
  const bool gray_v = kind == FrameKind::GrayRow || kind == FrameKind::GrayRowInverse;
  const bool inverse = kind == FrameKind::GrayColumnInverse || kind == FrameKind::GrayRowInverse;
  const int extent = gray_v ? ps.height : ps.width;
  const int shift = gray_bits(extent) - 1 - frame.index;
  const double step = ps.phase_steps > 0 ? 2 * std::numbers::pi * frame.index / ps.phase_steps : 0;
  const float ck = static_cast<float>(std::cos(step)), sk = static_cast<float>(std::sin(step));
  // Heterodyne periods other than phase_period: the fringe computed per sample (the
  // precomputed terms hold phase_period's).
  const bool other_period = (kind == FrameKind::PhaseColumn || kind == FrameKind::PhaseRow) && frame.period != 0;
  const double period = other_period ? frame_period(ps, frame) : ps.phase_period;
  const float omega = static_cast<float>(2 * std::numbers::pi / period), shift_phase = static_cast<float>(step);
  const float blur_decay = static_cast<float>(-2 * std::pow(std::numbers::pi / period, 2));
  auto fringe = [&](float x, float blur) { return 0.5f + 0.5f * std::exp(blur_decay * blur * blur) * std::cos(omega * x - shift_phase); };
  auto bit = [&](float x) {
    const int c = std::clamp(static_cast<int>(std::floor(x)), 0, extent - 1);
    const float b = static_cast<float>((gray_code(static_cast<std::uint32_t>(c)) >> shift) & 1u);
    return inverse ? 1.0f - b : b;
  };
  // The pattern at a sample: exact for the sinusoid under gaussian defocus (it only
  // attenuates), a 5-tap gaussian average across the sharp Gray stripes.
  auto pattern = [&](const ShadeTerm& t) -> float {
    switch (kind) {
      case FrameKind::White: return 1.0f;
      case FrameKind::Black: return 0.0f;
      case FrameKind::PhaseColumn: return other_period ? fringe(t.u, t.blur) : 0.5f + 0.5f * t.att_u * (t.cu * ck + t.su * sk);
      case FrameKind::PhaseRow: return other_period ? fringe(t.v, t.blur) : 0.5f + 0.5f * t.att_v * (t.cv * ck + t.sv * sk);
      default: break;
    }
    const float x = gray_u ? t.u : t.v;
    if (t.blur <= 0.05f) return bit(x);
    return 0.054f * bit(x - 2 * t.blur) + 0.242f * bit(x - t.blur) + 0.399f * bit(x) + 0.242f * bit(x + t.blur) +
           0.054f * bit(x + 2 * t.blur);
  };
  expose(g, view, frame_index, img, pattern);
}

void Renderer::shade_image(const ViewGeometry& g, const std::vector<std::uint8_t>& image, int width, int height, std::size_t view,
                           std::size_t frame_index, std::vector<std::uint16_t>& img) const {
  if (image.size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height))
    throw Error("", "projector image", fmt::format("{} bytes for {} x {}", image.size(), width, height));
  // Nearest projector pixel; under defocus a 3 x 3 gaussian of the neighbourhood.
  auto at = [&](float u, float v) {
    const int x = std::clamp(static_cast<int>(std::floor(u)), 0, width - 1), y = std::clamp(static_cast<int>(std::floor(v)), 0, height - 1);
    return image[static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x)] / 255.0f;
  };
  auto pattern = [&](const ShadeTerm& t) -> float {
    if (t.blur <= 0.05f) return at(t.u, t.v);
    float sum = 0;
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) sum += (dx == 0 ? 0.5f : 0.25f) * (dy == 0 ? 0.5f : 0.25f) * at(t.u + dx * t.blur, t.v + dy * t.blur);
    return sum;
  };
  expose(g, view, frame_index, img, pattern);
}

template <typename Pattern>
void Renderer::expose(const ViewGeometry& g, std::size_t view, std::size_t frame_index, std::vector<std::uint16_t>& img,
                      const Pattern& pattern) const {
  const auto& cam = rig_.camera;
  const auto& pr = rig_.projector;
  const double full = std::pow(2.0, cam.bit_depth) - 1;
  const double scale = full / 255.0;  // noise is specified in 8-bit gray levels
  const bool linear = pr.gamma == 1.0;
  const float black = static_cast<float>(pr.black), range = static_cast<float>(pr.white - pr.black);
  auto radiance = [&](const ShadeTerm& t) -> float {
    if (t.base == 0 && t.gain == 0) return 0.0f;
    const float p = pattern(t);
    return t.base + t.gain * (black + range * (linear ? p : static_cast<float>(std::pow(p, pr.gamma))));
  };
  const std::size_t n = g.centre.size();
  const std::size_t first_edge = g.terms.size() - g.edge_samples.size();
  // Supersampled silhouette pixels: their mean radiance, looked up by a sorted index.
  std::vector<float> edge_signal(g.edge_pixel.size());
  for (std::size_t e = 0; e < g.edge_pixel.size(); ++e) {
    float s = 0;
    for (std::size_t q = 0; q < 4; ++q) s += radiance(g.terms[first_edge + 4 * e + q]);
    edge_signal[e] = s / 4;
  }
  img.resize(n);  // every pixel is written below
  std::uint16_t* const out = img.data();  // raw pointers: no reload of the vectors inside the loop
  const std::int32_t* const term_of = g.term_of.data();
  const ShadeTerm* const terms = g.terms.data();
  const std::uint32_t* const edge_begin = g.edge_pixel.data();
  const std::uint32_t* const edge_end = edge_begin + g.edge_pixel.size();
  const float* const edge_values = edge_signal.data();
  const int width = cam.width;
  const long rows = cam.height;
  const double read2 = std::pow(rig_.noise.read_sigma * scale, 2), shot = rig_.noise.shot * scale;
  const float read = static_cast<float>(std::sqrt(read2));
  const float exposure = static_cast<float>(full * cam.exposure * cam.gain);
  const float* table = normal_table().data();
  const float top = static_cast<float>(full);
#pragma omp parallel for schedule(static)
  for (long v = 0; v < rows; ++v) {
    // One generator per row, seeded by (seed, view, frame, row): the same bytes whatever
    // the thread count.
    Random rng(rig_.noise.seed * 0x9E3779B97F4A7C15ull ^ (view << 40) ^ (frame_index << 24) ^ static_cast<std::uint64_t>(v));
    const std::size_t row = static_cast<std::size_t>(v) * static_cast<std::size_t>(width);
    const std::uint32_t* e = std::lower_bound(edge_begin, edge_end, static_cast<std::uint32_t>(row));
    // Thread-local copies: OpenMP shares the outer constants through pointers, which the
    // pixel loop would otherwise reload at every pixel.
    const float top_l = top, exposure_l = exposure, read_l = read;
    std::uint16_t* const out_l = out;
    const std::int32_t* const term_of_l = term_of;
    std::uint64_t bits = 0;  // five 12-bit table indices per 64-bit draw
    int left = 0;
    for (int u = 0; u < width; ++u) {
      const std::size_t k = row + static_cast<std::size_t>(u);
      float signal;
      if (e != edge_end && *e == k) {
        signal = edge_values[e - edge_begin];
        ++e;
      } else {
        const std::int32_t t = term_of_l[k];
        signal = t < 0 ? 0.0f : radiance(terms[t]);
      }
      const float x = exposure_l * signal;
      const float sigma = shot > 0 ? static_cast<float>(std::sqrt(read2 + shot * std::max(0.0f, x))) : read_l;
      if (left == 0) {
        bits = rng.next();
        left = 5;
      }
      const float y = x + sigma * table[bits & (kNormalTable - 1)];
      bits >>= 12;
      --left;
      // Saturation and quantization (min/max on values: std::clamp's references cost a
      // store-to-load round trip per pixel here).
      out_l[k] = static_cast<std::uint16_t>(std::min(std::max(y + 0.5f, 0.0f), top_l));
    }
  }
}

}  // namespace scanpipe::sim
