// The virtual rig: analytic images of a plane, ground truth, shadows, determinism.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>

#include <cmath>
#include <numbers>

#include "sim/render.hpp"
#include "sim/rig.hpp"
#include "sim_support.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::sim;
using namespace scanpipe::test;

namespace {
// A 400 x 400 mm square in the mesh's z = 0 plane, centred; the turntable puts it 500 mm
// in front of the camera, facing it.
Mesh square(double half = 200, double z = 0) {
  Mesh m;
  m.vertices.positions = {{-half, -half, z}, {half, -half, z}, {half, half, z}, {-half, half, z}};
  m.triangles = {{0, 1, 2}, {0, 2, 3}};
  return m;
}

Rig small_rig() {
  Rig r = rig_of(320, 256, 600, 320, 200, 450);
  r.noise.read_sigma = 2;
  r.noise.ambient = 0.1;
  return r;
}

Eigen::Vector3d plane_hit(const Rig& r, int u, int v) {
  const Eigen::Vector3d ray = pixel_ray(r.camera, u, v);
  return ray * (500.0 / ray.z());
}
}  // namespace

TEST(Sim, PlaneImageIsAnalyticWithinNoise) {
  Rig r = small_rig();
  r.camera.k1 = -0.1;  // with distortion: the rays bend, the plane stays exact
  r.camera.p1 = 0.001;
  r.patterns.heterodyne_periods = {16.8};  // a second period (beat 336 for 320 columns)
  const Renderer ren(r, square());
  const ViewGeometry g = ren.geometry(0);
  const auto frames = pattern_frames(r.patterns);
  ASSERT_EQ(frames[frames.size() - 5].period, 0);
  ASSERT_EQ(frames.back().period, 1);
  for (std::size_t f : {std::size_t{0}, frames.size() - 5, frames.size() - 1}) {  // white, a phase frame, a heterodyne one
    const auto img = ren.shade(g, frames[f], 0, f);
    double sum = 0, sum2 = 0;
    std::size_t n = 0;
    for (int v = 10; v < 246; v += 3)
      for (int u = 10; u < 310; u += 3) {
        const Eigen::Vector3d X = plane_hit(r, u, v);
        const Eigen::Vector3d C = r.projector.camera_from_projector.translation();
        const double lambert = Eigen::Vector3d(0, 0, -1).dot((C - X).normalized());
        const Eigen::Vector3d P = r.projector.camera_from_projector.inverse() * X;
        const double up = r.projector.fx * P.x() / P.z() + r.projector.cx, vp = r.projector.fy * P.y() / P.z() + r.projector.cy;
        if (up < 1 || vp < 1 || up > 318 || vp > 198) continue;
        const double pat = pattern_intensity(r.patterns, frames[f], up + 0.5, vp + 0.5);
        const double expect = 255 * 0.8 * (0.1 + (0.02 + 0.98 * pat) * lambert);
        const double got = img[static_cast<std::size_t>(v) * 320 + u];
        EXPECT_NEAR(got, expect, 10.5) << u << "," << v;  // 5 sigma of the read noise, plus rounding
        sum += got - expect;
        sum2 += (got - expect) * (got - expect);
        ++n;
      }
    ASSERT_GT(n, 1000u);
    EXPECT_NEAR(sum / static_cast<double>(n), 0.0, 0.5);  // unbiased
    // The residual is the read noise (sigma 2) and the rounding (1/sqrt 12).
    EXPECT_NEAR(std::sqrt(sum2 / static_cast<double>(n)), std::sqrt(4.0 + 1.0 / 12), 0.15);
  }
}

TEST(Sim, GroundTruthHasNoHolesInsideSurfaces) {
  // Rays that pass a shared vertex may meet a triangle's thin corner that covers no pixel
  // of the id buffer nearby: they must still find it. The default rig's three views with
  // the part square to the camera (before the fix: 0.4% of the part's pixels were holes).
  // (Tilted 45 degrees, as the default rig now has it, 28 pixels of the three views see
  // through hairline cracks where the built-in part's hole walls meet its top face.)
  Rig r = load_rig(SCANPIPE_CONFIG_DIR "/sim.yaml");
  r.turntable.axis_direction = Eigen::Vector3d(0, -1, 0);
  r.scene.turntable_from_mesh = Eigen::Isometry3d::Identity();
  const Renderer ren(r, load_scene(r));
  ViewGeometry g;
  for (std::size_t view = 0; view < 3; ++view) {
    ren.geometry(view, g);
    std::size_t holes = 0, hits = 0;
    const int W = g.width;
    for (int v = 1; v + 1 < g.height; ++v)
      for (int u = 1; u + 1 < W; ++u) {
        const auto& c = g.centre[static_cast<std::size_t>(v) * W + u];
        hits += c.hit;
        if (c.hit) continue;
        // A miss between two hits on one surface (within 1 mm of each other).
        for (const auto& [du, dv] : {std::pair{1, 0}, {0, 1}}) {
          const auto& a = g.centre[static_cast<std::size_t>(v - dv) * W + u - du];
          const auto& b = g.centre[static_cast<std::size_t>(v + dv) * W + u + du];
          if (a.hit && b.hit && std::abs(a.point.z() - b.point.z()) < 1) {
            if (std::getenv("SCANPIPE_DEBUG")) std::printf("hole at %d,%d: %.3f %.3f %.3f / %.3f %.3f %.3f\n", u, v, a.point.x(), a.point.y(), a.point.z(), b.point.x(), b.point.y(), b.point.z());
            ++holes;
            break;
          }
        }
      }
    EXPECT_GT(hits, 100000u) << view;
    EXPECT_EQ(holes, 0u) << "view " << view;
  }
}

TEST(Sim, GroundTruthMatchesDirectProjection) {
  Rig r = small_rig();
  r.camera.k1 = 0.05;
  r.camera.k2 = -0.01;
  const Renderer ren(r, square());
  const ViewGeometry g = ren.geometry(0);
  std::size_t checked = 0;
  for (int v = 0; v < 256; v += 7)
    for (int u = 0; u < 320; u += 7) {
      const Sample& s = g.centre[static_cast<std::size_t>(v) * 320 + u];
      ASSERT_TRUE(s.hit);
      const Eigen::Vector3d X = plane_hit(r, u, v);
      EXPECT_LT((s.point.cast<double>() - X).norm(), 1e-3);
      EXPECT_NEAR(s.normal.z(), -1.0, 1e-6);
      // The camera model maps the point back to its pixel, through the distortion.
      EXPECT_LT((project_point(r.camera, X) - Eigen::Vector2d(u, v)).norm(), 1e-6);
      const Eigen::Vector3d P = r.projector.camera_from_projector.inverse() * X;
      EXPECT_NEAR(s.projector.x(), r.projector.fx * P.x() / P.z() + r.projector.cx, 1e-3);
      EXPECT_NEAR(s.projector.y(), r.projector.fy * P.y() / P.z() + r.projector.cy, 1e-3);
      ++checked;
    }
  EXPECT_GT(checked, 1000u);
}

TEST(Sim, ShadowsWhereTheProjectorCannotSee) {
  Rig r = small_rig();
  Mesh m = square();
  // A 40 mm occluder 100 mm in front of the plate, left of centre: the projector (on the
  // right) casts its shadow further left on the plate.
  const std::uint32_t b = static_cast<std::uint32_t>(m.vertices.size());
  for (auto p : {Eigen::Vector3d(-60, -20, -100), Eigen::Vector3d(-20, -20, -100), Eigen::Vector3d(-20, 20, -100), Eigen::Vector3d(-60, 20, -100)})
    m.vertices.positions.push_back(p);
  m.triangles.push_back({b, b + 1, b + 2});
  m.triangles.push_back({b, b + 2, b + 3});
  const Renderer ren(r, m);
  const ViewGeometry g = ren.geometry(0);
  const Eigen::Vector3d C = r.projector.camera_from_projector.translation();
  std::size_t shadowed = 0, agree = 0, total = 0;
  for (int v = 0; v < 256; ++v)
    for (int u = 0; u < 320; ++u) {
      const Sample& s = g.centre[static_cast<std::size_t>(v) * 320 + u];
      if (!s.hit || s.point.z() < 499) continue;  // on the plate
      // Truth by geometry: does the segment to the projector cross the occluder plane inside it?
      const Eigen::Vector3d X = s.point.cast<double>();
      const double t = (400.0 - X.z()) / (C.z() - X.z());
      const Eigen::Vector3d y = X + t * (C - X);
      const bool blocked = y.x() > -60 && y.x() < -20 && y.y() > -20 && y.y() < 20;
      // Skip the half-pixel fringe of the shadow's outline.
      if (std::abs(y.x() + 60) < 1 || std::abs(y.x() + 20) < 1 || std::abs(std::abs(y.y()) - 20) < 1) continue;
      ++total;
      agree += s.lit == !blocked;
      shadowed += blocked;
    }
  EXPECT_GT(shadowed, 500u);
  EXPECT_GT(static_cast<double>(agree) / static_cast<double>(total), 0.999);
}

TEST(Sim, SameSeedSameBytes) {
  Rig r = small_rig();
  const Renderer ren(r, builtin_part());
  const ViewGeometry g = ren.geometry(0);
  const PatternFrame f{FrameKind::PhaseColumn, 1};
  EXPECT_EQ(ren.shade(g, f, 0, 5), ren.shade(g, f, 0, 5));
  EXPECT_NE(ren.shade(g, f, 0, 5), ren.shade(g, f, 0, 6));  // each frame its own noise
  Rig other = r;
  other.noise.seed = 2;
  const Renderer ren2(other, builtin_part());
  EXPECT_NE(ren.shade(g, f, 0, 5), ren2.shade(g, f, 0, 5));
  // Silhouettes of the part are supersampled.
  EXPECT_GT(g.edge_pixel.size(), 100u);
}

TEST(Sim, RigFileErrorsNameTheKey) {
  Scratch s;
  write_text(s.path("a.yaml"), "camera:\n  width: 640\n  fxx: 3\n");
  expect_error([&] { load_rig(s.path("a.yaml")); }, {"a.yaml", "line 3", "camera.fxx", "unknown"});
  write_text(s.path("b.yaml"), "camera:\n  bit_depth: 10\n");
  expect_error([&] { load_rig(s.path("b.yaml")); }, {"camera.bit_depth", "8, 12 or 16"});
  write_text(s.path("c.yaml"), "patterns:\n  phase_steps: 2\n");
  expect_error([&] { load_rig(s.path("c.yaml")); }, {"patterns.phase_steps"});
  write_text(s.path("d.yaml"), "noise:\n  read_sigma: lots\n");
  expect_error([&] { load_rig(s.path("d.yaml")); }, {"line 2", "noise.read_sigma"});
  write_text(s.path("e.yaml"), "camera:\n  fx: 3000\n  focal_length: 16\n");
  expect_error([&] { load_rig(s.path("e.yaml")); }, {"camera.focal_length", "not both"});
  write_text(s.path("f.yaml"), "camera:\n  focal_length: 16\n  pixel_size: -1\n");
  expect_error([&] { load_rig(s.path("f.yaml")); }, {"camera.pixel_size", "positive"});
}

TEST(Sim, RigFileLensAndSensor) {
  Scratch s;
  // A 16 mm lens on 5.3 um pixels: 16 / 0.0053 = 3018.9 pixels.
  write_text(s.path("a.yaml"), "camera:\n  focal_length: 16\n  pixel_size: 5.3\n");
  const Rig a = load_rig(s.path("a.yaml"));
  EXPECT_NEAR(a.camera.fx, 16 / 0.0053, 1e-9);
  EXPECT_NEAR(a.camera.fy, 16 / 0.0053, 1e-9);
  // The 1920x1200 preset's 5.86 um pixels with a 25 mm lens.
  write_text(s.path("b.yaml"), "camera:\n  preset: 1920x1200\n  focal_length: 25\n");
  const Rig b = load_rig(s.path("b.yaml"));
  EXPECT_EQ(b.camera.width, 1920);
  EXPECT_NEAR(b.camera.fx, 25 / 0.00586, 1e-9);
  EXPECT_NEAR(b.camera.cx, 959.5, 1e-12);
  // Projector presets, and a name that is none.
  write_text(s.path("c.yaml"), "projector:\n  preset: 912x1140\n");
  const Rig c = load_rig(s.path("c.yaml"));
  EXPECT_EQ(c.projector.width, 912);
  EXPECT_EQ(c.projector.height, 1140);
  EXPECT_EQ(c.projector.fx, 1600);
  EXPECT_NEAR(c.projector.cy, 569.5, 1e-12);
  write_text(s.path("d.yaml"), "projector:\n  preset: 1024x768\n");
  expect_error([&] { load_rig(s.path("d.yaml")); }, {"d.yaml", "projector.preset", "'1024x768' is not a preset (1280x800, 912x1140)"});
}
