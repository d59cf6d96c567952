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

// Rasterizes triangles (vertices in the device frame) through a pinhole f, c. Vertices are
// projected once (`screen`: buffer x, y and 1/z per vertex); each triangle's edge functions
// are stepped across its bounding box, 1/z interpolated linearly on the screen.
void rasterize(IdBuffer& b, const std::vector<Eigen::Vector3d>& verts, const std::vector<std::array<std::uint32_t, 3>>& tris,
               double fx, double fy, double cx, double cy, std::vector<Eigen::Vector3d>& screen) {
  b.id.assign(static_cast<std::size_t>(b.w) * b.h, -1);
  b.inv_z.assign(static_cast<std::size_t>(b.w) * b.h, 0.0f);
  screen.resize(verts.size());
  for (std::size_t i = 0; i < verts.size(); ++i) {
    const Eigen::Vector3d& p = verts[i];
    const double iz = p.z() >= 1.0 ? 1.0 / p.z() : -1.0;  // -1: behind or at the device
    screen[i] = {fx * p.x() * iz + cx - b.u0, fy * p.y() * iz + cy - b.v0, iz};
  }
  const std::size_t W = static_cast<std::size_t>(b.w);
  for (std::size_t t = 0; t < tris.size(); ++t) {
    const Eigen::Vector3d& q0 = screen[tris[t][0]];
    const Eigen::Vector3d& q1 = screen[tris[t][1]];
    const Eigen::Vector3d& q2 = screen[tris[t][2]];
    if (q0.z() < 0 || q1.z() < 0 || q2.z() < 0) continue;
    const double area = (q1.x() - q0.x()) * (q2.y() - q0.y()) - (q1.y() - q0.y()) * (q2.x() - q0.x());
    if (std::abs(area) < 1e-12) continue;
    const int i0 = std::max(0, static_cast<int>(std::floor(std::min({q0.x(), q1.x(), q2.x()}))));
    const int i1 = std::min(b.w - 1, static_cast<int>(std::ceil(std::max({q0.x(), q1.x(), q2.x()}))));
    const int j0 = std::max(0, static_cast<int>(std::floor(std::min({q0.y(), q1.y(), q2.y()}))));
    const int j1 = std::min(b.h - 1, static_cast<int>(std::ceil(std::max({q0.y(), q1.y(), q2.y()}))));
    if (i0 > i1 || j0 > j1) continue;
    // Barycentric weight of vertex k at (i, j): an affine function e_k = A i + B j + C
    // (the edge opposite k, over the area).
    const double inv = 1.0 / area;
    auto edge = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& c, double& A, double& B, double& C) {
      A = -(c.y() - a.y()) * inv;
      B = (c.x() - a.x()) * inv;
      C = ((c.y() - a.y()) * a.x() - (c.x() - a.x()) * a.y()) * inv;
    };
    double A0, B0, C0, A1, B1, C1, A2, B2, C2;
    edge(q1, q2, A0, B0, C0);
    edge(q2, q0, A1, B1, C1);
    edge(q0, q1, A2, B2, C2);
    // 1/z as an affine function of (i, j) too.
    const double Az = A0 * q0.z() + A1 * q1.z() + A2 * q2.z(), Bz = B0 * q0.z() + B1 * q1.z() + B2 * q2.z(),
                 Cz = C0 * q0.z() + C1 * q1.z() + C2 * q2.z();
    for (int j = j0; j <= j1; ++j) {
      double w0 = A0 * i0 + B0 * j + C0, w1 = A1 * i0 + B1 * j + C1, w2 = A2 * i0 + B2 * j + C2;
      double z = Az * i0 + Bz * j + Cz;
      std::int32_t* const id = b.id.data() + static_cast<std::size_t>(j) * W;
      float* const depth = b.inv_z.data() + static_cast<std::size_t>(j) * W;
      // Selects, not branches: with triangles a few pixels wide, whether a pixel is inside
      // is a coin toss for the branch predictor. A pixel centre on a shared edge may round
      // to outside both triangles: a hair of overlap (the z-test settles it) leaves no crack.
      constexpr double inside = -1e-9;
      for (int i = i0; i <= i1; ++i, w0 += A0, w1 += A1, w2 += A2, z += Az) {
        const float zf = static_cast<float>(z);
        const bool nearer = (w0 >= inside) & (w1 >= inside) & (w2 >= inside) & (zf > depth[i]);
        depth[i] = nearer ? zf : depth[i];
        id[i] = nearer ? static_cast<std::int32_t>(t) : id[i];
      }
    }
  }
}

// sin(2 pi t) for any t, to ~4e-6: reduced to a quarter turn, then Taylor to degree 9.
// The texture and the fringe terms take two to four per pixel; libm's sinf was a third of
// the geometry pass.
inline float sin_turns(float t) {
  t -= std::floor(t + 0.5f);                // [-0.5, 0.5)
  t = t > 0.25f ? 0.5f - t : t;             // sin(pi - x) = sin(x)
  t = t < -0.25f ? -0.5f - t : t;
  const float x = 2 * std::numbers::pi_v<float> * t, x2 = x * x;
  return x * (1 + x2 * (-1.0f / 6 + x2 * (1.0f / 120 + x2 * (-1.0f / 5040 + x2 * (1.0f / 362880)))));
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

// Buffers of the geometry pass kept from view to view: fresh pages cost more than the work
// on them (a page fault each 4 KiB).
struct Renderer::Scratch {
  std::mutex mutex;
  IdBuffer camera, projector;
  std::vector<Eigen::Vector3d> verts, pverts, screen, normals;
  std::vector<float> shadow_depth;  // the projector's nearest 1/z over each 3 x 3 neighbourhood
  std::vector<float> depth;
  std::vector<std::uint8_t> edge;
  std::vector<float> outside;
};

Renderer::~Renderer() = default;

Renderer::Renderer(const Rig& rig, Mesh scene)
    : rig_(rig), scene_(std::move(scene)), camera_(calibration(rig.camera)), scratch_(std::make_unique<Scratch>()) {
  const auto& c = rig_.camera;
  rays_.resize(static_cast<std::size_t>(c.width) * c.height);
#pragma omp parallel for schedule(static)
  for (int v = 0; v < c.height; ++v)
    for (int u = 0; u < c.width; ++u) rays_[static_cast<std::size_t>(v) * c.width + u] = undistort_ray(camera_, u, v);
  // The ideal (undistorted) image the pixels look through.
  ideal_min_ = Eigen::Vector2d::Constant(1e300);
  ideal_max_ = Eigen::Vector2d::Constant(-1e300);
  for (const auto& r : rays_) {
    const Eigen::Vector2d q(c.fx * r.x() + c.cx, c.fy * r.y() + c.cy);
    ideal_min_ = ideal_min_.cwiseMin(q);
    ideal_max_ = ideal_max_.cwiseMax(q);
  }
  // The triangles around each vertex (compressed rows), for rays the id buffer misleads.
  const auto& tris = scene_.triangles;
  ring_start_.assign(scene_.vertices.positions.size() + 1, 0);
  for (const auto& f : tris)
    for (const std::uint32_t v : f) ++ring_start_[v + 1];
  for (std::size_t v = 0; v + 1 < ring_start_.size(); ++v) ring_start_[v + 1] += ring_start_[v];
  ring_.resize(3 * tris.size());
  std::vector<std::uint32_t> next(ring_start_.begin(), ring_start_.end() - 1);
  for (std::size_t t = 0; t < tris.size(); ++t)
    for (const std::uint32_t v : tris[t]) ring_[next[v]++] = static_cast<std::uint32_t>(t);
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
  Scratch& sc = *scratch_;
  IdBuffer& cb = sc.camera;
  IdBuffer& pb = sc.projector;
  g.edge_pixel.clear();
  g.edge_samples.clear();
  g.width = cam.width;
  g.height = cam.height;
  g.pose = view_pose(rig_, view);
  auto& verts = sc.verts;
  verts.resize(scene_.vertices.positions.size());
  for (std::size_t i = 0; i < verts.size(); ++i) verts[i] = g.pose * scene_.vertices.positions[i];
  const auto& tris = scene_.triangles;
  // Unit face normals, once per triangle rather than per pixel.
  sc.normals.resize(tris.size());
  for (std::size_t t = 0; t < tris.size(); ++t) {
    const auto& f = tris[t];
    sc.normals[t] = (verts[f[1]] - verts[f[0]]).cross(verts[f[2]] - verts[f[0]]).normalized();
  }

  // Camera id buffer over the ideal image that the distorted pixels look through.
  cb.u0 = std::floor(ideal_min_.x()) - 2;
  cb.v0 = std::floor(ideal_min_.y()) - 2;
  cb.w = static_cast<int>(std::ceil(ideal_max_.x() - cb.u0)) + 3;
  cb.h = static_cast<int>(std::ceil(ideal_max_.y() - cb.v0)) + 3;
  rasterize(cb, verts, tris, cam.fx, cam.fy, cam.cx, cam.cy, sc.screen);

  // Projector depth buffer for shadows, then its 3 x 3 maximum (separable): a point is lit
  // when nothing nearer the projector lies within a pixel of it.
  const Eigen::Isometry3d proj_from_cam = pr.camera_from_projector.inverse();
  sc.pverts.resize(verts.size());
  for (std::size_t i = 0; i < verts.size(); ++i) sc.pverts[i] = proj_from_cam * verts[i];
  pb.w = pr.width;
  pb.h = pr.height;
  rasterize(pb, sc.pverts, tris, pr.fx, pr.fy, pr.cx, pr.cy, sc.screen);
  {
    const int W = pb.w, H = pb.h;
    std::vector<float>& out = sc.shadow_depth;
    out.resize(pb.inv_z.size());
    sc.depth.resize(pb.inv_z.size());
    float* const rowmax = sc.depth.data();  // scratch: the horizontal pass
    for (int y = 0; y < H; ++y) {
      const float* r = pb.inv_z.data() + static_cast<std::size_t>(y) * W;
      float* o = rowmax + static_cast<std::size_t>(y) * W;
      for (int x = 0; x < W; ++x) o[x] = std::max({r[std::max(0, x - 1)], r[x], r[std::min(W - 1, x + 1)]});
    }
    for (int y = 0; y < H; ++y) {
      const float* up = rowmax + static_cast<std::size_t>(std::max(0, y - 1)) * W;
      const float* mid = rowmax + static_cast<std::size_t>(y) * W;
      const float* down = rowmax + static_cast<std::size_t>(std::min(H - 1, y + 1)) * W;
      float* o = out.data() + static_cast<std::size_t>(y) * W;
      for (int x = 0; x < W; ++x) o[x] = std::max({up[x], mid[x], down[x]});
    }
  }
  const Eigen::Vector3d proj_centre = pr.camera_from_projector.translation();
  const Eigen::Isometry3d mesh_from_cam = g.pose.inverse();
  const float tex = static_cast<float>(rig_.scene.albedo_texture);
  auto round_int = [](double x) { return static_cast<int>(std::floor(x + 0.5)); };

  auto sample = [&](const Eigen::Vector3d& ray, bool thorough) {
    Sample s;
    const double ui = cam.fx * ray.x() + cam.cx - cb.u0, vi = cam.fy * ray.y() + cam.cy - cb.v0;
    const int i = round_int(ui), j = round_int(vi);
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
    // The triangle the rasterizer put at the nearest buffer pixel usually holds the hit.
    // When it does not (the ray passes near a triangle edge), the other corners of the
    // buffer cell around the ray, the nearest hit of them; then the rest of the 3 x 3.
    // No surface at any corner of the cell: background (most of a typical image).
    const std::int32_t centre_id = cb.at(i, j);
    test(centre_id);
    if (tri < 0) {
      const int si = ui >= i ? 1 : -1, sj = vi >= j ? 1 : -1;
      const std::int32_t a = cb.at(i + si, j), b = cb.at(i, j + sj), c = cb.at(i + si, j + sj);
      if (centre_id < 0 && a < 0 && b < 0 && c < 0) return s;
      if (a != centre_id) test(a);
      if (b != centre_id && b != a) test(b);
      if (c != centre_id && c != a && c != b) test(c);
      if (tri < 0)
        for (int dj = -1; dj <= 1; ++dj)
          for (int di = -1; di <= 1; ++di)
            if ((di || dj) && !(di == si && dj == 0) && !(di == 0 && dj == sj) && !(di == si && dj == sj)) test(cb.at(i + di, j + dj));
      // Still none: the ray may meet the thin corner of a triangle that covers no buffer
      // pixel nearby, next to a shared vertex; such a triangle shares a vertex with a
      // candidate. For pixel centres (the ground truth) the triangles around the
      // candidates' vertices are tried, each vertex once; silhouette subsamples, where
      // misses are the rule, skip it.
      if (tri < 0 && thorough) {
        std::array<std::uint32_t, 27> seen;
        std::size_t n_seen = 0;
        for (int dj = -1; dj <= 1; ++dj)
          for (int di = -1; di <= 1; ++di) {
            const std::int32_t t = cb.at(i + di, j + dj);
            if (t < 0) continue;
            for (const std::uint32_t corner : tris[static_cast<std::size_t>(t)]) {
              if (std::find(seen.begin(), seen.begin() + static_cast<long>(n_seen), corner) != seen.begin() + static_cast<long>(n_seen)) continue;
              seen[n_seen++] = corner;
              for (std::uint32_t k = ring_start_[corner]; k < ring_start_[corner + 1]; ++k) test(static_cast<std::int32_t>(ring_[k]));
            }
          }
      }
    }
    if (tri < 0) return s;
    const auto& f = tris[static_cast<std::size_t>(tri)];
    const Eigen::Vector3d p = best * ray;
    Eigen::Vector3d n = sc.normals[static_cast<std::size_t>(tri)];
    if (n.dot(-p) < 0) n = -n;
    s.hit = true;
    s.point = p.cast<float>();
    s.normal = n.cast<float>();
    const Eigen::Vector3d pp = proj_from_cam * p;
    const double inv_z = 1.0 / pp.z();
    const double up = pr.fx * pp.x() * inv_z + pr.cx, vp = pr.fy * pp.y() * inv_z + pr.cy;
    s.projector = Eigen::Vector2f(static_cast<float>(up), static_cast<float>(vp));
    const int pi = round_int(up), pj = round_int(vp);
    if (pi >= 0 && pj >= 0 && pi < pr.width && pj < pr.height) {
      // Lit when nothing lies in front of it as the projector sees it (0.5 mm bias).
      const float nearest = sc.shadow_depth[static_cast<std::size_t>(pj) * static_cast<std::size_t>(pr.width) + static_cast<std::size_t>(pi)];
      s.lit = nearest > 0 && pp.z() <= 1.0 / nearest + 0.5 + 2e-3 * pp.z();
    }
    const Eigen::Vector3d l = (proj_centre - p).normalized();
    s.lambert = static_cast<float>(std::max(0.0, n.dot(l)));
    const Eigen::Vector3d m = mesh_from_cam * p;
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
    // The texture, periods 23 and 17 mm, in single precision.
    s.albedo = static_cast<float>(albedo) * (1 + tex * sin_turns(static_cast<float>(m.x() / 23)) * sin_turns(static_cast<float>(m.y() / 17)));
    if (pr.defocus > 0 && pr.focus_distance > 0) s.blur = static_cast<float>(pr.defocus * std::abs(pp.z() - pr.focus_distance));
    return s;
  };

  g.centre.resize(rays_.size());  // reused memory when `g` held a view
  auto& depth = sc.depth;          // a compact depth image for the edge tests: -1 where no surface
  depth.resize(rays_.size());
  const long n = static_cast<long>(rays_.size());
#pragma omp parallel for schedule(dynamic, 4096)
  for (long k = 0; k < n; ++k) {
    const std::size_t i = static_cast<std::size_t>(k);
    g.centre[i] = sample(rays_[i], true);
    depth[i] = g.centre[i].hit ? g.centre[i].point.z() : -1.0f;
  }

  // Silhouettes and occlusion steps: a pixel whose 8-neighbour differs in hit or by more
  // than 1 mm in depth, tested on the depth image.
  const int W = cam.width, H = cam.height;
  const std::size_t Wz = static_cast<std::size_t>(W);
  auto& edge = sc.edge;
  edge.resize(depth.size());
  std::vector<float>& outside = sc.outside;  // the rows beyond the image: no surface
  outside.assign(Wz, -1.0f);
  auto differ = [](float a, float b) { return ((a < 0) != (b < 0)) | ((a >= 0) & (std::abs(a - b) > 1.0f)); };
  for (int v = 0; v < H; ++v) {
    const float* const mid = depth.data() + static_cast<std::size_t>(v) * Wz;
    const float* const up = v > 0 ? mid - Wz : outside.data();
    const float* const down = v + 1 < H ? mid + Wz : outside.data();
    std::uint8_t* const e = edge.data() + static_cast<std::size_t>(v) * Wz;
    auto at = [&](const float* row, int u) { return u < 0 || u >= W ? -1.0f : row[u]; };
    auto border = [&](int u) {
      bool d = false;
      for (int du = -1; du <= 1; ++du) d |= differ(mid[u], at(up, u + du)) | differ(mid[u], at(down, u + du)) | (du != 0 && differ(mid[u], at(mid, u + du)));
      return static_cast<std::uint8_t>(d);
    };
    // Interior pixels without bounds tests; e (bytes) may alias the rows for all the
    // compiler knows: it does not.
#pragma omp simd
    for (int u = 1; u < W - 1; ++u) {
      const float z = mid[u];
      e[u] = static_cast<std::uint8_t>(differ(z, up[u - 1]) | differ(z, up[u]) | differ(z, up[u + 1]) | differ(z, mid[u - 1]) |
                                       differ(z, mid[u + 1]) | differ(z, down[u - 1]) | differ(z, down[u]) | differ(z, down[u + 1]));
    }
    e[0] = border(0);
    e[W - 1] = border(W - 1);
  }
  for (std::size_t k = 0; k < edge.size(); ++k)
    if (edge[k]) g.edge_pixel.push_back(static_cast<std::uint32_t>(k));
  // Their 2 x 2 subsamples: rays interpolated bilinearly from the per-pixel table (the
  // distortion is smooth: off by ~1e-7 pixels at a quarter pixel).
  auto ray_at = [&](double u, double v) {
    const int u0 = std::clamp(static_cast<int>(std::floor(u)), 0, W - 2), v0 = std::clamp(static_cast<int>(std::floor(v)), 0, H - 2);
    const double fu = u - u0, fv = v - v0;
    const std::size_t k = static_cast<std::size_t>(v0) * Wz + static_cast<std::size_t>(u0);
    return Eigen::Vector3d((1 - fv) * ((1 - fu) * rays_[k] + fu * rays_[k + 1]) + fv * ((1 - fu) * rays_[k + Wz] + fu * rays_[k + Wz + 1]));
  };
  g.edge_samples.resize(4 * g.edge_pixel.size());
  const long ne = static_cast<long>(g.edge_pixel.size());
#pragma omp parallel for schedule(static)
  for (long e = 0; e < ne; ++e) {
    const std::uint32_t k = g.edge_pixel[static_cast<std::size_t>(e)];
    const double u = static_cast<double>(k % static_cast<std::uint32_t>(W)), v = static_cast<double>(k / static_cast<std::uint32_t>(W));
    std::size_t q = 4 * static_cast<std::size_t>(e);
    for (double dv : {-0.25, 0.25})
      for (double du : {-0.25, 0.25}) g.edge_samples[q++] = sample(ray_at(u + du, v + dv), false);
  }
  // The per-view part of shading, once for all frames.
  const auto& ps = rig_.patterns;
  const double ambient = rig_.noise.ambient;
  g.term_of.resize(g.centre.size());
  std::int32_t hits = 0;
  for (std::size_t k = 0; k < depth.size(); ++k) g.term_of[k] = depth[k] >= 0 ? hits++ : -1;
  const std::size_t first_edge = static_cast<std::size_t>(hits);
  const std::size_t nterms = first_edge + g.edge_samples.size();
  ShadeTerms& T = g.terms;
  const bool phase = ps.phase_steps > 0, rows = phase && ps.phase_rows;
  for (auto* a : {&T.base, &T.gain, &T.u, &T.v, &T.blur}) a->resize(nterms);
  for (auto* a : {&T.cu, &T.su, &T.attenuation}) a->resize(phase ? nterms : 0);
  for (auto* a : {&T.cv, &T.sv}) a->resize(rows ? nterms : 0);
  const float inv_period = phase ? static_cast<float>(1 / ps.phase_period) : 0.0f;
  const float blur_decay = phase ? static_cast<float>(-2 * std::pow(std::numbers::pi / ps.phase_period, 2)) : 0.0f;
  const float ambient_f = static_cast<float>(ambient);
  auto term = [&](const Sample& s, std::size_t t) {
    const bool hit = s.hit;
    T.base[t] = hit ? s.albedo * ambient_f : 0.0f;
    T.gain[t] = hit && s.lit ? s.albedo * s.lambert : 0.0f;
    T.u[t] = s.projector.x() + 0.5f;
    T.v[t] = s.projector.y() + 0.5f;
    const float blur = hit && s.blur > 0.05f ? s.blur : 0.0f;
    T.blur[t] = blur;
    if (!phase) return;
    // Single precision: the phase at 1280 columns of 16 px is within 1e-4 rad.
    const float pu = T.u[t] * inv_period;
    T.cu[t] = sin_turns(pu + 0.25f);
    T.su[t] = sin_turns(pu);
    T.attenuation[t] = blur > 0 ? std::exp(blur_decay * blur * blur) : 1.0f;
    if (!rows) return;
    const float pv = T.v[t] * inv_period;
    T.cv[t] = sin_turns(pv + 0.25f);
    T.sv[t] = sin_turns(pv);
  };
#pragma omp parallel for schedule(static)
  for (long k = 0; k < n; ++k) {
    const std::int32_t t = g.term_of[static_cast<std::size_t>(k)];
    if (t >= 0) term(g.centre[static_cast<std::size_t>(k)], static_cast<std::size_t>(t));
  }
  const long nes = static_cast<long>(g.edge_samples.size());
#pragma omp parallel for schedule(static)
  for (long e = 0; e < nes; ++e) term(g.edge_samples[static_cast<std::size_t>(e)], first_edge + static_cast<std::size_t>(e));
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
  const float edge_period = static_cast<float>(std::ldexp(1.0, shift + 1)), edge_scale = 1.0f / edge_period;
  auto bit = [&](float x) {
    const int c = std::clamp(static_cast<int>(std::floor(x)), 0, extent - 1);
    const float b = static_cast<float>((gray_code(static_cast<std::uint32_t>(c)) >> shift) & 1u);
    return inverse ? 1.0f - b : b;
  };
  // The pattern at a sample: exact for the sinusoid under gaussian defocus (it only
  // attenuates), a 5-tap gaussian average across the sharp Gray stripes.
  const ShadeTerms& T = g.terms;
  const float* const coord = gray_v || kind == FrameKind::PhaseRow ? T.v.data() : T.u.data();
  const float* const blur = T.blur.data();
  const float* const cos_term = kind == FrameKind::PhaseRow ? T.cv.data() : T.cu.data();
  const float* const sin_term = kind == FrameKind::PhaseRow ? T.sv.data() : T.su.data();
  const float* const attenuation = T.attenuation.data();
  auto pattern = [&](std::size_t t) -> float {
    switch (kind) {
      case FrameKind::White: return 1.0f;
      case FrameKind::Black: return 0.0f;
      case FrameKind::PhaseColumn:
      case FrameKind::PhaseRow:
        return other_period ? fringe(coord[t], blur[t]) : 0.5f + 0.5f * attenuation[t] * (cos_term[t] * ck + sin_term[t] * sk);
      default: break;
    }
    const float x = coord[t], b = blur[t];
    // Gray bit `shift` flips only at odd multiples of 2^shift: farther than the taps
    // reach from the nearest one, the blur leaves the bit as it is.
    const float r = x * edge_scale - 0.5f;
    if (b == 0 || std::abs(r - std::floor(r + 0.5f)) * edge_period > 2 * b) return bit(x);
    return 0.054f * bit(x - 2 * b) + 0.242f * bit(x - b) + 0.399f * bit(x) + 0.242f * bit(x + b) + 0.054f * bit(x + 2 * b);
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
  const ShadeTerms& T = g.terms;
  auto pattern = [&](std::size_t t) -> float {
    const float u = T.u[t], v = T.v[t], b = T.blur[t];
    if (b == 0) return at(u, v);
    float sum = 0;
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) sum += (dx == 0 ? 0.5f : 0.25f) * (dy == 0 ? 0.5f : 0.25f) * at(u + dx * b, v + dy * b);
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
  const float* const base = g.terms.base.data();
  const float* const gain = g.terms.gain.data();
  auto radiance = [&](std::size_t t) -> float {
    if (gain[t] == 0) return base[t];  // in shadow, or no surface (0)
    const float p = pattern(t);
    // The polynomial sine can dip a hair below 0, where pow() of a fractional exponent is NaN.
    return base[t] + gain[t] * (black + range * (linear ? p : static_cast<float>(std::pow(std::max(p, 0.0f), pr.gamma))));
  };
  const std::size_t n = g.centre.size();
  const std::size_t first_edge = g.terms.size() - g.edge_samples.size();
  // Supersampled silhouette pixels: their mean radiance, looked up by a sorted index.
  std::vector<float> edge_signal(g.edge_pixel.size());
  for (std::size_t e = 0; e < g.edge_pixel.size(); ++e) {
    float s = 0;
    for (std::size_t q = 0; q < 4; ++q) s += radiance(first_edge + 4 * e + q);
    edge_signal[e] = s / 4;
  }
  img.resize(n);  // every pixel is written below
  std::uint16_t* const out = img.data();  // raw pointers: no reload of the vectors inside the loop
  const std::int32_t* const term_of = g.term_of.data();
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
        signal = t < 0 ? 0.0f : radiance(static_cast<std::size_t>(t));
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
      // Saturation and quantization: the lower clamp on the integer, where it is a
      // conditional move (on the float it was a branch, mispredicted half the time on the
      // noise around black).
      out_l[k] = static_cast<std::uint16_t>(std::max(static_cast<int>(std::min(y + 0.5f, top_l)), 0));
    }
  }
}

}  // namespace scanpipe::sim
