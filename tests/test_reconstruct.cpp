// Decoding and triangulation scored against the simulator's ground truth.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "reconstruct/calibrate.hpp"
#include "reconstruct/reconstruct.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"
#include "sim_support.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

namespace {
sim::Rig test_rig(double noise) {
  // A 912-column projector, as a DLP engine, 150 mm beside a 640 x 512 camera.
  sim::Rig r = rig_of(640, 512, 1500, 912, 570, 1500, 150, 490);
  r.camera.k1 = -0.05;
  r.patterns.phase_steps = 4;
  r.patterns.phase_period = 16;
  r.noise.read_sigma = noise;
  r.scene.albedo = 0.7;
  r.scene.albedo_texture = 0.25;
  return r;
}

struct Score {
  double valid_share = 0, column_rms = 0, outliers = 0, rms_mm = 0, row_rms = 0;
  std::size_t lit = 0;
};

Score decode_and_score(const sim::Rig& rig, const DecodeOptions& options = {}) {
  const sim::Renderer ren(rig, sim::builtin_part());
  const sim::ViewGeometry g = ren.geometry(0);
  Decoder dec(rig.patterns, rig.camera.width, rig.camera.height, rig.camera.bit_depth, options);
  const auto frames = pattern_frames(rig.patterns);
  for (std::size_t f = 0; f < frames.size(); ++f) {
    const auto img = ren.shade(g, frames[f], 0, f);
    dec.add(img.data());
  }
  const DecodedView d = dec.finish();
  Score s;
  double sum2 = 0, sum3 = 0, sum_row = 0;
  std::size_t valid = 0, out = 0;
  const Manifest m = sim::rig_manifest(rig);
  const PointCloud cloud = triangulate(d, m);
  for (std::size_t i = 0; i < g.centre.size(); ++i) {
    const auto& t = g.centre[i];
    // Lit pixels off silhouettes (a mixed pixel has no single true column).
    if (!t.hit || !t.lit || t.lambert < 0.2) continue;
    if (std::binary_search(g.edge_pixel.begin(), g.edge_pixel.end(), static_cast<std::uint32_t>(i))) continue;
    ++s.lit;
    if (std::isnan(d.column[i])) continue;
    ++valid;
    const double err = d.column[i] - t.projector.x();
    if (std::abs(err) > 1) ++out;
    else sum2 += err * err;
    if (!d.row.empty()) sum_row += std::pow(d.row[i] - t.projector.y(), 2);
  }
  // 3D error on the same pixels (lit, off silhouettes), and the worst of all points.
  std::vector<char> scored(g.centre.size(), 0);
  for (std::size_t i = 0; i < g.centre.size(); ++i) {
    const auto& t = g.centre[i];
    scored[i] = t.hit && t.lit && t.lambert >= 0.2;
  }
  for (auto e : g.edge_pixel) scored[e] = 0;
  std::size_t n3 = 0;
  for (std::size_t k = 0; k < cloud.size(); ++k) {
    const auto& px = cloud.pixels[k];
    const std::size_t i = static_cast<std::size_t>(px.y()) * rig.camera.width + px.x();
    if (!scored[i]) continue;
    const double e2 = (cloud.positions[k] - g.centre[i].point.cast<double>()).squaredNorm();
    if (e2 > 1.0) continue;  // counted as a column outlier above
    sum3 += e2;
    ++n3;
  }
  s.valid_share = static_cast<double>(valid) / static_cast<double>(s.lit);
  s.column_rms = std::sqrt(sum2 / static_cast<double>(valid - out));
  s.outliers = static_cast<double>(out) / static_cast<double>(valid);
  s.rms_mm = std::sqrt(sum3 / static_cast<double>(n3));
  s.row_rms = std::sqrt(sum_row / static_cast<double>(valid));
  return s;
}
}  // namespace

TEST(Reconstruct, NoiselessDecodeIsExactToAFewHundredthsOfAPixel) {
  const Score s = decode_and_score(test_rig(0.0));
  std::printf("noiseless: %zu lit, valid %.4f, column RMS %.4f px, outliers %.5f, 3D RMS %.4f mm\n", s.lit, s.valid_share, s.column_rms, s.outliers, s.rms_mm);
  EXPECT_GT(s.lit, 40000u);
  EXPECT_GT(s.valid_share, 0.99);
  EXPECT_LT(s.column_rms, 0.02);  // the target without noise
  EXPECT_LT(s.outliers, 1e-4);
  EXPECT_LT(s.rms_mm, 0.02);
}

TEST(Reconstruct, NoisyDecodeAndTriangulation) {
  const Score s = decode_and_score(test_rig(2.0));
  std::printf("sigma 2: %zu lit, valid %.4f, column RMS %.4f px, outliers %.5f, 3D RMS %.4f mm\n", s.lit, s.valid_share, s.column_rms, s.outliers, s.rms_mm);
  EXPECT_GT(s.valid_share, 0.98);
  EXPECT_LT(s.column_rms, 0.06);  // the target with 4 steps at sigma 2
  EXPECT_LT(s.outliers, 1e-4);
  EXPECT_LT(s.rms_mm, 0.1);
}

TEST(Reconstruct, WrappedPhaseMatchesAtan2) {
  double worst = 0;
  for (int k = 0; k < 20000; ++k) {
    const double a = 2 * std::numbers::pi * k / 20000.0;
    for (double r : {1e-3, 1.0, 350.0}) {
      const float y = static_cast<float>(r * std::sin(a)), x = static_cast<float>(r * std::cos(a));
      double ref = std::atan2(static_cast<double>(y), static_cast<double>(x));
      if (ref < 0) ref += 2 * std::numbers::pi;
      const double got = wrapped_phase(y, x);
      ASSERT_GE(got, 0.0);
      ASSERT_LT(got, 2 * std::numbers::pi);
      worst = std::max(worst, std::abs(std::remainder(got - ref, 2 * std::numbers::pi)));
    }
  }
  std::printf("wrapped_phase: worst error %.3g rad\n", worst);
  EXPECT_LT(worst, 1e-5);  // 2.5e-5 projector pixels at a 16 px period
  EXPECT_EQ(wrapped_phase(0, 0), 0.0f);
}

TEST(Reconstruct, HeterodyneUnwrapsWithoutGrayCode) {
  sim::Rig rig = test_rig(0.0);  // 912 projector columns
  rig.patterns.gray_columns = false;
  rig.patterns.heterodyne_periods = {18, 18.25};  // beats 144 and 1314
  const Score clean = decode_and_score(rig);
  rig.noise.read_sigma = 2.0;
  const Score noisy = decode_and_score(rig);
  std::printf("heterodyne: noiseless valid %.4f, %.4f px; sigma 2 valid %.4f, %.4f px, outliers %.5f, 3D RMS %.4f mm\n", clean.valid_share,
              clean.column_rms, noisy.valid_share, noisy.column_rms, noisy.outliers, noisy.rms_mm);
  EXPECT_GT(clean.valid_share, 0.99);
  EXPECT_LT(clean.column_rms, 0.02);
  EXPECT_LT(clean.outliers, 1e-4);
  EXPECT_GT(noisy.valid_share, 0.98);
  EXPECT_LT(noisy.column_rms, 0.06);
  EXPECT_LT(noisy.outliers, 1e-4);
  // With the Gray code projected too, it checks the heterodyne result.
  rig.patterns.gray_columns = true;
  const Score both = decode_and_score(rig);
  EXPECT_GT(both.valid_share, 0.98);
  EXPECT_LT(both.outliers, 1e-4);
}

TEST(Reconstruct, EightBitFramesReusedDecoderAndRayTableAgree) {
  const sim::Rig rig = test_rig(2.0);
  const sim::Renderer ren(rig, sim::builtin_part());
  const sim::ViewGeometry g = ren.geometry(0);
  const auto frames = pattern_frames(rig.patterns);
  std::vector<std::vector<std::uint16_t>> wide(frames.size());
  std::vector<std::vector<std::uint8_t>> narrow(frames.size());
  for (std::size_t f = 0; f < frames.size(); ++f) {
    wide[f] = ren.shade(g, frames[f], 0, f);
    narrow[f].assign(wide[f].begin(), wide[f].end());
  }
  Decoder a(rig.patterns, rig.camera.width, rig.camera.height, 8);
  for (const auto& f : wide) a.add(f.data());
  const DecodedView da = a.finish();
  const Manifest m = sim::rig_manifest(rig);
  const PointCloud ca = triangulate(da, m);
  ASSERT_GT(ca.size(), 40000u);
  // The same decoder again (after a different view), fed 8-bit frames, into reused outputs.
  Decoder b(rig.patterns, rig.camera.width, rig.camera.height, 8);
  for (const auto& f : narrow) b.add(f.data());
  b.restart();
  for (std::size_t f = 0; f < narrow.size(); ++f) b.add(narrow[(f + 5) % narrow.size()].data());  // scrambled: another "view"
  DecodedView db = b.finish();
  b.restart();
  for (const auto& f : narrow) b.add(f.data());
  b.finish(db);
  const RayTable rays = ray_table(m);
  PointCloud cb;
  triangulate(db, rays, cb);
  triangulate(db, rays, cb);
  ASSERT_EQ(db.reason, da.reason);
  for (std::size_t i = 0; i < da.column.size(); ++i)
    if (!std::isnan(da.column[i])) {
      ASSERT_EQ(da.column[i], db.column[i]) << i;
    }
  ASSERT_EQ(cb.size(), ca.size());
  EXPECT_EQ(cb.pixels, ca.pixels);
  EXPECT_EQ(cb.positions, ca.positions);
  EXPECT_EQ(cb.quality, ca.quality);
  Decoder twelve(rig.patterns, rig.camera.width, rig.camera.height, 12);
  expect_error([&] { twelve.add(narrow[0].data()); }, {"8-bit frame", "12-bit"});
}

TEST(Reconstruct, LocalFitLowersTheNoise) {
  const sim::Rig rig = test_rig(2.0);
  DecodeOptions o;
  const Score raw = decode_and_score(rig, o);
  o.local_fit = true;
  const Score fit = decode_and_score(rig, o);
  std::printf("local fit: column RMS %.4f px raw, %.4f px fitted; 3D RMS %.4f / %.4f mm; valid %.4f / %.4f\n", raw.column_rms, fit.column_rms,
              raw.rms_mm, fit.rms_mm, raw.valid_share, fit.valid_share);
  EXPECT_LT(fit.column_rms, 0.7 * raw.column_rms);  // measured 0.59
  EXPECT_LT(fit.rms_mm, 0.7 * raw.rms_mm);
  EXPECT_EQ(fit.valid_share, raw.valid_share);  // the same pixels, smoothed
  EXPECT_LT(fit.outliers, 1e-4);
}

TEST(Reconstruct, DecoderRefusesExtraFramesAndEarlyFinish) {
  const sim::Rig rig = test_rig(0);
  Decoder dec(rig.patterns, 4, 4, 8);
  std::vector<std::uint16_t> px(16, 100);
  expect_error([&] { dec.finish(); }, {"0 of 26 frames"});
  for (int i = 0; i < 26; ++i) dec.add(px.data());
  expect_error([&] { dec.add(px.data()); }, {"more than the 26 frames"});
  const DecodedView d = dec.finish();
  EXPECT_EQ(d.valid(), 0u);  // flat frames: no contrast anywhere
  EXPECT_EQ(d.reason[0], Invalid::Shadow);
}

TEST(Reconstruct, RowsAndLeastSquaresTriangulation) {
  // Rows unwrapped by their Gray code, then by heterodyne beats alone.
  sim::Rig gray = test_rig(2.0);
  gray.patterns.gray_rows = true;
  gray.patterns.phase_rows = true;
  sim::Rig heterodyne = test_rig(2.0);
  heterodyne.patterns.gray_columns = false;
  heterodyne.patterns.phase_rows = true;
  heterodyne.patterns.heterodyne_periods = {18, 18.25};
  for (const auto& [name, rig] : {std::pair{"gray", gray}, {"heterodyne", heterodyne}}) {
    const Score s = decode_and_score(rig);
    std::printf("%s rows: valid %.4f, column RMS %.4f px, row RMS %.4f px, 3D RMS %.4f mm\n", name, s.valid_share, s.column_rms, s.row_rms,
                s.rms_mm);
    EXPECT_GT(s.valid_share, 0.98) << name;
    EXPECT_LT(s.row_rms, 0.1) << name;
    EXPECT_LT(s.rms_mm, 0.1) << name;
    EXPECT_LT(s.outliers, 1e-4) << name;
  }
}

TEST(Reconstruct, GammaCorrectionRestoresTheSinusoid) {
  // 16-bit frames: at 8 bits the quantization of the dark end, stretched by the inverse
  // curve, costs more than the curve itself (measured: 0.020 px uncorrected, 0.034 px corrected).
  sim::Rig rig = test_rig(0.0);
  rig.camera.bit_depth = 16;
  rig.projector.gamma = 2.2;
  const Score raw = decode_and_score(rig);
  DecodeOptions o;
  o.gamma = 2.2;
  const Score fixed = decode_and_score(rig, o);
  std::printf("gamma 2.2: column RMS %.4f px uncorrected, %.4f px corrected\n", raw.column_rms, fixed.column_rms);
  EXPECT_GT(raw.column_rms, 3 * fixed.column_rms);
  EXPECT_LT(fixed.column_rms, 0.03);
}

TEST(Reconstruct, MeasuredResponseCurveRestoresTheSinusoid) {
  sim::Rig rig = test_rig(0.0);
  rig.camera.bit_depth = 16;
  rig.projector.gamma = 2.2;
  // Measure the response as on a rig: uniform gray frames at 18 levels k * 15 / 255 (exact
  // in 8 bits), each pixel's (I - B) / (W - B) averaged over the lit surface.
  const sim::Renderer ren(rig, sim::builtin_part());
  const sim::ViewGeometry g = ren.geometry(0);
  const int W = rig.projector.width, H = rig.projector.height;
  auto frame_of = [&](int level, std::size_t index) {
    std::vector<std::uint16_t> out;
    ren.shade_image(g, std::vector<std::uint8_t>(static_cast<std::size_t>(W) * H, static_cast<std::uint8_t>(level)), W, H, 0, index, out);
    return out;
  };
  const auto white = frame_of(255, 100), black = frame_of(0, 101);
  std::vector<double> response;
  for (int k = 0; k <= 17; ++k) {
    const auto img = frame_of(15 * k, 102 + static_cast<std::size_t>(k));
    double sum = 0;
    std::size_t n = 0;
    for (std::size_t i = 0; i < img.size(); ++i)
      if (g.centre[i].hit && g.centre[i].lit && white[i] > black[i] + 1000) {
        sum += (static_cast<double>(img[i]) - black[i]) / (static_cast<double>(white[i]) - black[i]);
        ++n;
      }
    response.push_back(sum / static_cast<double>(n));
  }
  EXPECT_NEAR(response[9], std::pow(9.0 / 17, 2.2), 0.01);
  DecodeOptions o;
  o.response = response;
  const Score fixed = decode_and_score(rig, o);
  const Score raw = decode_and_score(rig);
  std::printf("measured response (18 levels): column RMS %.4f px uncorrected, %.4f px corrected\n", raw.column_rms, fixed.column_rms);
  EXPECT_GT(raw.column_rms, 3 * fixed.column_rms);
  EXPECT_LT(fixed.column_rms, 0.03);
  // Bad curves are named.
  o.response = {0, 0.5, 0.4, 1};
  expect_error([&] { Decoder(rig.patterns, 8, 8, 16, o); }, {"response[2]", "does not rise"});
  o.response = {0, 1};
  o.gamma = 2.2;
  expect_error([&] { Decoder(rig.patterns, 8, 8, 16, o); }, {"response", "not both"});
}

TEST(Calibrate, RecoversTheRigFromBoardViews) {
  // A board seen in six poses by a 640 x 512 camera; the rig is recovered from the frames.
  sim::Rig rig = rig_of(640, 512, 1300, 912, 570, 1100, 150, 500);
  rig.camera.k1 = -0.05;
  rig.scene.mesh = "builtin:board";
  rig.scene.checker = 15;
  rig.noise.read_sigma = 1.0;
  rig.noise.ambient = 0.1;
  rig.patterns.gray_rows = rig.patterns.phase_rows = true;
  const double d = std::numbers::pi / 180;
  // Strong tilts constrain the focal lengths (a fronto-parallel board cannot).
  for (auto [t, r] : {std::pair{Eigen::Vector3d(0, 0, 500), Eigen::Vector3d(0, 0, 0)},
                      {Eigen::Vector3d(20, -10, 520), Eigen::Vector3d(30, 0, 5)},
                      {Eigen::Vector3d(-15, 10, 480), Eigen::Vector3d(-25, 25, 0)},
                      {Eigen::Vector3d(10, 15, 540), Eigen::Vector3d(5, -30, -5)},
                      {Eigen::Vector3d(-10, -15, 470), Eigen::Vector3d(-30, -10, 10)},
                      {Eigen::Vector3d(0, 5, 510), Eigen::Vector3d(15, 30, 0)},
                      {Eigen::Vector3d(5, 0, 490), Eigen::Vector3d(-20, -25, -10)},
                      {Eigen::Vector3d(-5, 5, 530), Eigen::Vector3d(25, -20, 15)}}) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = (Eigen::AngleAxisd(r.z() * d, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(r.y() * d, Eigen::Vector3d::UnitY()) *
                  Eigen::AngleAxisd(r.x() * d, Eigen::Vector3d::UnitX())).toRotationMatrix();
    T.translation() = t;
    rig.free_views.camera_from_mesh.push_back(T);
  }
  Scratch s;
  const sim::Renderer ren(rig, sim::load_scene(rig));
  sim::render_recording(ren, s.path("board"));
  const CalibrationResult r = calibrate_recording(s.path("board"));
  const auto& c = r.calibration;
  std::printf("calibration: %d views, camera fx %.2f fy %.2f (rms %.3f), projector fx %.2f fy %.2f (rms %.3f), baseline %.3f mm\n",
              r.views, c.camera.K(0, 0), c.camera.K(1, 1), r.camera_rms, c.projector.K(0, 0), c.projector.K(1, 1), r.projector_rms, c.T.norm());
  EXPECT_GE(r.views, 7);
  EXPECT_NEAR(c.camera.K(0, 0), 1300, 0.005 * 1300);  // the 0.5%
  EXPECT_NEAR(c.camera.K(1, 1), 1300, 0.005 * 1300);
  EXPECT_NEAR(c.projector.K(0, 0), 1100, 0.005 * 1100);
  EXPECT_NEAR(c.projector.K(1, 1), 1100, 0.005 * 1100);
  EXPECT_NEAR(c.T.norm(), 150, 0.5);  // baseline within 0.5 mm
  write_calibration(s.path("calib.yaml"), r);
  Manifest back;
  read_calibration(s.path("calib.yaml"), back);
  EXPECT_NEAR((back.T - c.T).norm(), 0, 1e-9);
  EXPECT_NEAR((back.camera.K - c.camera.K).norm(), 0, 1e-9);
  write_text(s.path("bad.yaml"), "%YAML:1.0\n---\ncamera_width: 640\n");
  expect_error([&] { read_calibration(s.path("bad.yaml"), back); }, {"bad.yaml", "camera_height"});
  // The same board pose twice (view 1's frames replaced by copies of view 0's) is
  // refused, naming both views, rather than counted as a new view.
  for (const auto& f : std::filesystem::directory_iterator(s.path("board/view_000")))
    std::filesystem::copy_file(f.path(), s.path("board/view_001/" + f.path().filename().string()),
                               std::filesystem::copy_options::overwrite_existing);
  expect_error([&] { calibrate_recording(s.path("board")); }, {"board", "view 1", "where view 0 did", "duplicated view"});
}

TEST(Calibrate, TheTurntableAxisFromABoardOnTheTable) {
  // The shipped board-on-turntable rig, its camera shrunk to 640 x 512 for speed, and its
  // axis moved and tilted off the nominal one: the calibration must find the rig's.
  sim::Rig rig = sim::load_rig(SCANPIPE_CONFIG_DIR "/turntable-board.yaml");
  set_camera(rig, 640, 512, 1500);
  rig.turntable.axis_point = Eigen::Vector3d(8, -5, 510);
  rig.turntable.axis_direction = Eigen::Vector3d(0.03, -0.68, -0.73).normalized();
  Scratch s;
  const sim::Renderer ren(rig, sim::load_scene(rig));
  const Manifest m = sim::render_recording(ren, s.path("tt"));
  const TurntableCalibration r = calibrate_turntable(s.path("tt"), m);
  const Eigen::Vector3d d = rig.turntable.axis_direction, c = rig.turntable.axis_point;
  const double direction_deg = std::acos(std::min(1.0, r.axis.direction.dot(d))) * 180 / std::numbers::pi;
  const Eigen::Vector3d off = r.axis.point - c;
  const double from_axis = (off - off.dot(d) * d).norm();
  std::printf("turntable: %d views, direction %.4f deg off, point %.3f mm off the axis, angles rms %.4f deg, residual %.3f mm\n", r.views,
              direction_deg, from_axis, r.angle_rms_deg, r.axis_residual);
  EXPECT_EQ(r.views, 7);
  EXPECT_LT(direction_deg, 0.1);
  EXPECT_LT(from_axis, 0.5);
  EXPECT_LT(r.angle_rms_deg, 0.05);
  // The priors it gives: each view's motion from the first as the rig made it.
  for (std::size_t v = 1; v < m.views.size(); ++v) {
    const Eigen::Isometry3d truth = Eigen::Isometry3d(m.views[0].pose) * Eigen::Isometry3d(m.views[v].pose).inverse();
    const Eigen::Isometry3d ours = turntable_world_from_view(r.axis, m.views[0].turntable_deg).inverse() *
                                   turntable_world_from_view(r.axis, m.views[v].turntable_deg);
    const Eigen::Isometry3d e = truth.inverse() * ours;
    EXPECT_LT(Eigen::AngleAxisd(e.linear()).angle() * 180 / std::numbers::pi, 0.1) << "view " << v;
    EXPECT_LT((e * Eigen::Vector3d(0, 0, 500) - Eigen::Vector3d(0, 0, 500)).norm(), 0.5) << "view " << v << " at the part";
  }
  // Written into a calibration file and read back.
  CalibrationResult cr;
  cr.calibration = m;
  cr.calibration.turntable = r.axis;
  write_calibration(s.path("calib.yaml"), cr);
  const CalibrationResult back = read_calibration_result(s.path("calib.yaml"));
  EXPECT_NEAR((back.calibration.turntable.point - r.axis.point).norm(), 0, 1e-9);
  EXPECT_NEAR((back.calibration.turntable.direction - r.axis.direction).norm(), 0, 1e-9);
  // Too few boards is an error naming the recording.
  Manifest one = m;
  one.views.resize(2);
  write_manifest(s.path("tt"), one);
  expect_error([&] { calibrate_turntable(s.path("tt"), m); }, {"tt", "found in 2 views", "at least 3"});
}
