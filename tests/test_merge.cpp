// Merge and reduce: a simulated turntable run of CGAL's fandisk registered from priors off
// by a few degrees, fused and simplified through `scanpipe merge`; the overlap of two views
// no denser than a single view after the k-means reduction; bad pose files.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <numbers>
#include <random>
#include <set>

#include <fmt/format.h>

#include "core/io.hpp"
#include "core/recording.hpp"
#include "pipeline/merge.hpp"
#include "reconstruct/calibrate.hpp"
#include "simplify/metrics.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;
namespace fs = std::filesystem;

namespace {
// Eight views of the fandisk (scaled to a 145 mm diagonal) 45 degrees apart on the default
// rig's tilted table, rendered once per test process and removed when it exits.
const std::string& fandisk_run() {
  static const Scratch scratch;
  static const std::string dir = [] {
    const std::string d = scratch.dir().string();
    write_text(d + "/rig.yaml",
               "camera: {width: 512, height: 400, fx: 1200, fy: 1200}\n"
               "projector: {width: 640, height: 400, fx: 1100, fy: 1100, pose: {translation: [120, 0, 0], rotation_deg: [0, -13.5, 0]}}\n"
               "turntable: {axis_point: [0, 0, 500], axis_direction: [0, -0.7071068, -0.7071068]}\n");
    const RunResult r = run_scanpipe("sim render --rig " + d + "/rig.yaml --scene " + data_file("meshes/fandisk.off") +
                                     " --scale 100 --turntable 8 -o " + d + "/rec");
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return d;
  }();
  return dir;
}

// The fandisk run's views (decoded, grid normals), their true poses and the true part,
// read once per test process.
struct TrueViews {
  std::vector<PointCloud> views;
  std::vector<Eigen::Isometry3d> poses;
  Mesh part;
};
const TrueViews& fandisk_true_views() {
  static const TrueViews t = [] {
    const std::string rec = fandisk_run() + "/rec";
    TrueViews v;
    recording_views(rec, v.views, v.poses);
    v.part = read_mesh(rec + "/" + read_manifest(rec).scene);
    return v;
  }();
  return t;
}

std::string write_poses_file(const std::string& path, const std::vector<Eigen::Isometry3d>& poses) {
  std::string text = "views:\n";
  for (std::size_t v = 0; v < poses.size(); ++v) {
    text += fmt::format("  - id: {}\n    world_from_view: [", v);
    for (int i = 0; i < 16; ++i) text += fmt::format("{}{:.17g}", i ? ", " : "", poses[v].matrix()(i / 4, i % 4));
    text += "]\n";
  }
  write_text(path, text);
  return path;
}
}  // namespace

TEST(Merge, ATurntableRunFromAnOffPriorIsRegisteredAndReduced) {
  const std::string d = fandisk_run();
  const Manifest m = read_manifest(d + "/rec");
  ASSERT_EQ(m.views.size(), 8u);
  std::vector<Eigen::Isometry3d> truth, priors;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  for (std::size_t v = 0; v < m.views.size(); ++v) {
    truth.emplace_back(Eigen::Isometry3d(m.views[v].pose).inverse());
    Eigen::Isometry3d off = Eigen::Isometry3d::Identity();
    if (v) {  // 2-5 degrees and 1.5-3 mm (1-2% of the diagonal) off; view 0 held
      off.linear() = Eigen::AngleAxisd((3.5 + 1.5 * u(rng)) * std::numbers::pi / 180, Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized()).toRotationMatrix();
      off.translation() = (2.2 + 0.7 * u(rng)) * Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
    }
    // About the part (the scene's origin), as a turntable's angle and axis errors are.
    priors.push_back(off * truth.back());
  }
  Scratch s;
  const RunResult r = run_scanpipe("merge --recording " + d + "/rec --poses " + write_poses_file(s.path("prior.yaml"), priors) + " -o " +
                                   s.path("part.ply") + " --ratio 0.1 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["views"], 8);
  const auto est = read_poses(s.path("part.poses.yaml"), 8);
  double worst = 0;
  for (std::size_t v = 1; v < 8; ++v) worst = std::max(worst, rotation_between_deg(truth[v], est[v]));
  std::printf("fandisk, 8 rendered views, priors 2-5 deg off: worst view %.4f deg from the truth, %.1f s registering\n", worst,
              j["registration"]["seconds"].get<double>());
  EXPECT_LT(worst, 0.15);
  // The report's registration: every candidate pair (a turntable of 8 has at least its ring
  // of 8), each pose's uncertainty, the joint refinement's refreshes.
  EXPECT_GE(j["registration"]["pairs"].size(), 8u);
  EXPECT_EQ(j["registration"]["poses"].size(), 8u);
  EXPECT_GT(j["registration"]["joint_refreshes"].get<int>(), 0);
  EXPECT_EQ(j["registration"]["joint_converged"], true);
  EXPECT_GT(j["registration"]["joint_seconds"].get<double>(), 0);
  EXPECT_GT(j["registration"]["final_seconds"].get<double>(), 0) << "a merge ends with the final pass";
  EXPECT_LT(j["registration"]["final_seconds"].get<double>(), j["registration"]["joint_seconds"].get<double>());
  EXPECT_EQ(j["parameters"]["fuse_kept"], true) << "the kept points are fused unless --no-fuse";
  EXPECT_GT(j["seconds"]["fuse"].get<double>(), 0);
  for (const char* step : {"transform", "low_quality", "simplify"}) EXPECT_GT(j["seconds"][step].get<double>(), 0) << step;
  EXPECT_TRUE(fs::exists(s.path("part.report.json")));
  const PointCloud reduced = read_cloud(s.path("part.ply"));
  EXPECT_NEAR(static_cast<double>(reduced.size()), 0.1 * j["merged_points"].get<double>(), 0.05 * 0.1 * j["merged_points"].get<double>());
  ASSERT_EQ(reduced.view_ids.size(), reduced.size()) << "each point keeps its view id";
  std::set<int> ids(reduced.view_ids.begin(), reduced.view_ids.end());
  EXPECT_EQ(ids.size(), 8u);
}

// --pair-normal-agreement reaches the joint registration and the report; the views are
// still placed (the figures of what it changes: bench_scan, docs/registration.md).
TEST(Merge, PairsWhoseNormalsAgreeAreAnOptionOfTheCommand) {
  const std::string d = fandisk_run();
  Scratch s;
  const RunResult r = run_scanpipe("merge --recording " + d + "/rec -o " + s.path("part.ply") + " --pair-normal-agreement 20 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["parameters"]["pair_normal_agreement_deg"], 20.0);
  const Manifest m = read_manifest(d + "/rec");
  const auto est = read_poses(s.path("part.poses.yaml"), 8);
  double worst = 0;
  for (std::size_t v = 1; v < 8; ++v) worst = std::max(worst, rotation_between_deg(Eigen::Isometry3d(m.views[v].pose).inverse(), est[v]));
  std::printf("fandisk, 8 rendered views, from the recording's poses, agreeing pairs: worst view %.4f deg from the truth\n", worst);
  EXPECT_LT(worst, 0.1);  // measured 0.0447
}

TEST(Merge, ARecordingWithNoPriorIsPlacedOrRefusedByName) {
  // This run is sparse (512 x 400) and the fandisk nearly symmetric: pairs whose best motion
  // has a far rival nearly as good are refused. Either every view is placed right, or the
  // command fails naming the view and why each of its pairs was refused; never a quiet
  // wrong merge. (Dense views place every pair: test_registration's Coarse tests.)
  const std::string d = fandisk_run();
  const Manifest m = read_manifest(d + "/rec");
  Scratch s;
  const RunResult r = run_scanpipe("merge --recording " + d + "/rec --no-prior -o " + s.path("part.ply"));
  if (r.exit_code != 0) {
    std::printf("fandisk, 8 rendered views, no prior: refused: %s\n", r.err.c_str());
    EXPECT_NE(r.err.find("cannot be placed without a prior"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("pair ("), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(s.path("part.ply"))) << "nothing written on failure";
  } else {
    // No prior: view 0's frame is the world's; compare the views' motions relative to it.
    const auto est = read_poses(s.path("part.poses.yaml"), 8);
    const Eigen::Isometry3d truth0 = Eigen::Isometry3d(m.views[0].pose).inverse();
    double worst = 0;
    for (std::size_t v = 1; v < 8; ++v)
      worst = std::max(worst, rotation_between_deg(truth0.inverse() * Eigen::Isometry3d(m.views[v].pose).inverse(), est[0].inverse() * est[v]));
    std::printf("fandisk, 8 rendered views, no prior: worst view %.4f deg from the truth\n", worst);
    EXPECT_LT(worst, 0.15);
  }
  const RunResult both = run_scanpipe("merge --recording " + d + "/rec --no-prior --no-register -o " + s.path("x.ply"));
  EXPECT_NE(both.exit_code, 0);
  EXPECT_NE(both.err.find("exclude each other"), std::string::npos) << both.err;
}

TEST(Merge, PriorsFromACalibratedTurntableAxis) {
  // The shipped board-on-turntable rig recorded, its axis calibrated into a calibration
  // file, and that axis giving the fandisk run's priors (both rigs share the turntable).
  Scratch s;
  const RunResult render = run_scanpipe("sim render --rig " SCANPIPE_CONFIG_DIR "/turntable-board.yaml -o " + s.path("board"));
  ASSERT_EQ(render.exit_code, 0) << render.err;
  const RunResult cal = run_scanpipe("calibrate-turntable " + s.path("board") + " -o " + s.path("calib.yaml") + " --json");
  ASSERT_EQ(cal.exit_code, 0) << cal.err;
  const auto c = nlohmann::json::parse(cal.out);
  std::printf("turntable axis: %s\n", c["summary"].get<std::string>().c_str());
  EXPECT_LT(c["angle_rms_deg"].get<double>(), 0.05);
  Manifest calib;
  read_calibration(s.path("calib.yaml"), calib);
  ASSERT_TRUE(calib.turntable.known());
  EXPECT_LT(std::acos(std::min(1.0, calib.turntable.direction.dot(Eigen::Vector3d(0, -1, -1).normalized()))) * 180 / std::numbers::pi, 0.05)
      << "the rig's axis is (0, -0.707, -0.707)";
  const std::string d = fandisk_run();
  const Manifest m = read_manifest(d + "/rec");
  const RunResult r =
      run_scanpipe("merge --recording " + d + "/rec --turntable " + s.path("calib.yaml") + " -o " + s.path("part.ply") + " --no-fuse --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["parameters"]["fuse_kept"], false);
  EXPECT_EQ(j["seconds"]["fuse"].get<double>(), 0);
  const auto est = read_poses(s.path("part.poses.yaml"), 8);
  double worst = 0;
  for (std::size_t v = 1; v < 8; ++v) {
    const Eigen::Isometry3d truth = Eigen::Isometry3d(m.views[0].pose) * Eigen::Isometry3d(m.views[v].pose).inverse();
    worst = std::max(worst, rotation_between_deg(truth, est[0].inverse() * est[v]));
  }
  std::printf("fandisk from the calibrated axis: worst view %.4f deg from the truth\n", worst);
  EXPECT_LT(worst, 0.15);
  // A calibration file without an axis is refused by name.
  CalibrationResult bare = read_calibration_result(s.path("calib.yaml"));
  bare.calibration.turntable = {};
  write_calibration(s.path("bare.yaml"), bare);
  const RunResult none = run_scanpipe("merge --recording " + d + "/rec --turntable " + s.path("bare.yaml") + " -o " + s.path("x.ply"));
  EXPECT_NE(none.exit_code, 0);
  EXPECT_NE(none.err.find("bare.yaml"), std::string::npos) << none.err;
  EXPECT_NE(none.err.find("calibrate-turntable"), std::string::npos) << none.err;
  EXPECT_FALSE(fs::exists(s.path("x.ply")));
}

TEST(Merge, AnOverlapIsNoDenserThanASingleView) {
  // Two views of one plane, overlapping over the middle third: after the reduction the
  // overlap holds about as many points per area as the parts only one view saw.
  std::vector<PointCloud> views(2);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  for (int v = 0; v < 2; ++v)
    for (int i = 0; i < 40000; ++i) {
      const double x = v == 0 ? 2 * u(rng) : 1 + 2 * u(rng), y = 3 * u(rng);
      views[static_cast<std::size_t>(v)].positions.emplace_back(x, y, 0.3 * std::sin(x) * std::cos(y));
      views[static_cast<std::size_t>(v)].normals.push_back(Eigen::Vector3d(-0.3 * std::cos(x) * std::cos(y), 0.3 * std::sin(x) * std::sin(y), 1).normalized());
    }
  MergeOptions o;
  o.register_views = false;
  o.ratio = 0.05;
  const MergeResult r = merge_views(views, {Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity()}, o);
  auto density = [&](double x0, double x1) {
    std::size_t n = 0;
    for (const auto& p : r.reduced.positions) n += p.x() >= x0 && p.x() < x1;
    return static_cast<double>(n) / (x1 - x0);
  };
  const double single = 0.5 * (density(0.1, 0.9) + density(2.1, 2.9)), overlap = density(1.1, 1.9);
  std::printf("kept per unit of x: single view %.0f, overlap %.0f (input 2x denser there)\n", single, overlap);
  EXPECT_LT(overlap, 1.25 * single);
  EXPECT_GT(overlap, 0.75 * single);
}

TEST(Merge, FusedKeptPointsLieCloserToThePartThanTheViewsOwn) {
  // The fandisk run's views at their true poses, reduced to 10% with and without the
  // fusion of the kept points; measured against the true part.
  const TrueViews& t = fandisk_true_views();
  MergeOptions o;
  o.register_views = false;
  const MergeResult fused = merge_views(t.views, t.poses, o);
  o.fuse_kept = false;
  const MergeResult own = merge_views(t.views, t.poses, o);
  ASSERT_EQ(fused.kept, own.kept) << "fusion moves the kept points, it does not choose them";
  const double d_fused = distance_to_mesh(fused.reduced, t.part).mean, d_own = distance_to_mesh(own.reduced, t.part).mean;
  std::printf("kept points' mean distance to the part: %.4f mm as measured, %.4f mm fused (%.0f ms)\n", d_own, d_fused, 1000 * fused.seconds.fuse);
  EXPECT_LT(d_fused, 0.85 * d_own);
  EXPECT_EQ(fused.reduced.view_ids, own.reduced.view_ids);
}

TEST(Merge, LowQualityPointsAreLeftOutOnlyWhereBetterOnesAreNear) {
  // A plane: view 0 measured it well over x in [0, 2], view 1 poorly over [1, 3]. View 1's
  // points where view 0's lie are left out; beyond x = 2 they are the only measurement and
  // stay (the cubes of 4 spacings reach at most two cubes past the last good point).
  std::vector<PointCloud> views(2);
  const double h = 0.01;
  for (int v = 0; v < 2; ++v)
    for (int i = 0; i <= 200; ++i)
      for (int j = 0; j <= 100; ++j) {
        views[static_cast<std::size_t>(v)].positions.emplace_back(v + i * h, j * h, 0);
        views[static_cast<std::size_t>(v)].normals.emplace_back(0, 0, 1);
        views[static_cast<std::size_t>(v)].quality.push_back(v == 0 ? 30.0 : 5.0);
      }
  MergeOptions o;
  o.register_views = false;
  o.fuse_kept = false;
  const std::vector<Eigen::Isometry3d> poses(2, Eigen::Isometry3d::Identity());
  const MergeResult r = merge_views(views, poses, o);
  ASSERT_FALSE(r.left_out.empty());
  std::size_t far_kept = 0;
  for (std::size_t i = 0; i < r.left_out.size(); ++i) {
    EXPECT_EQ(r.left_out.view_ids[i], 1);
    EXPECT_LT(r.left_out.positions[i].x(), 2 + 8 * h + 1e-9);
  }
  for (std::size_t i = 0; i < r.merged.size(); ++i) {
    if (r.merged.view_ids[i] != 1) continue;
    EXPECT_GT(r.merged.positions[i].x(), 2 - 1e-9) << "a poor point where a good one lies was kept";
    far_kept += r.merged.positions[i].x() > 2 + 8 * h + 1e-9;
  }
  EXPECT_EQ(far_kept, 92u * 101u) << "every poor point beyond the good ones' reach stays";
  EXPECT_EQ(r.merged.size() + r.left_out.size(), 2u * 201u * 101u);
  o.min_quality = 0;
  EXPECT_TRUE(merge_views(views, poses, o).left_out.empty());
  o.min_quality = -1;
  expect_error([&] { merge_views(views, poses, o); }, {"min_quality", "-1"});
  o.min_quality = 10;
  o.quality_cover = 0;
  expect_error([&] { merge_views(views, poses, o); }, {"quality_cover", "positive"});
}

TEST(Merge, LeavingOutCoveredLowQualityPointsBringsTheMergeCloserToThePart) {
  // The fandisk run's views at their true poses, reduced to 10% with every point and with
  // the default min_quality; measured against the true part.
  const TrueViews& t = fandisk_true_views();
  MergeOptions o;
  o.register_views = false;
  const MergeResult filtered = merge_views(t.views, t.poses, o);
  o.min_quality = 0;
  const MergeResult every = merge_views(t.views, t.poses, o);
  const double d_filtered = distance_to_mesh(filtered.reduced, t.part).mean, d_every = distance_to_mesh(every.reduced, t.part).mean;
  std::printf("left out %zu of %zu merged points; mean distance to the part %.4f mm, every point %.4f mm\n", filtered.left_out.size(),
              every.merged.size(), d_filtered, d_every);
  EXPECT_GT(filtered.left_out.size(), 0u);
  EXPECT_LT(filtered.left_out.size(), every.merged.size() / 5);
  EXPECT_LT(d_filtered, d_every);
}

// A registration whose joint refinement stopped at its cap says so on the summary line; a
// converged one, or none (the views merged at their given poses), adds nothing.
TEST(Merge, ARegistrationStoppedShortIsACaveatOfTheSummary) {
  MultiviewResult r;
  r.joint_refreshes = 60;
  r.joint_converged = false;
  const std::string caveat = registration_caveat(r);
  EXPECT_NE(caveat.find("stopped at 60 refreshes before converging"), std::string::npos) << caveat;
  r.joint_converged = true;
  EXPECT_EQ(registration_caveat(r), "");
  r = MultiviewResult{};
  EXPECT_EQ(registration_caveat(r), "") << "no joint refinement ran";
}

TEST(Merge, BadPoseFilesAndUnplaceableViewsAreClearErrors) {
  Scratch s;
  write_text(s.path("few.yaml"), "views:\n  - id: 0\n    world_from_view: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n");
  expect_error([&] { read_poses(s.path("few.yaml"), 2); }, {"few.yaml", "key views", "1 poses for 2 views"});
  write_text(s.path("skew.yaml"), "views:\n  - id: 0\n    world_from_view: [2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n");
  expect_error([&] { read_poses(s.path("skew.yaml"), 1); }, {"skew.yaml", "views[0].world_from_view", "not a rigid motion"});
  write_text(s.path("short.yaml"), "views:\n  - id: 0\n    world_from_view: [1, 0, 0]\n");
  expect_error([&] { read_poses(s.path("short.yaml"), 1); }, {"short.yaml", "3 numbers"});
  // A recording whose views the priors put far apart: the merge fails naming the view and
  // writes nothing.
  const std::string d = fandisk_run();
  const Manifest m = read_manifest(d + "/rec");
  std::vector<Eigen::Isometry3d> priors;
  for (std::size_t v = 0; v < m.views.size(); ++v) priors.emplace_back(Eigen::Isometry3d(m.views[v].pose).inverse());
  priors[3].translation() += Eigen::Vector3d(500, 0, 0);
  const RunResult r = run_scanpipe("merge --recording " + d + "/rec --poses " + write_poses_file(s.path("far.yaml"), priors) + " -o " + s.path("part.ply"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("view 3"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("cannot be placed"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(s.path("part.ply")));
  EXPECT_FALSE(fs::exists(s.path("part.poses.yaml")));
  const RunResult both = run_scanpipe("merge a.ply --recording " + d + "/rec -o " + s.path("x.ply"));
  EXPECT_EQ(both.exit_code, 2);
}
