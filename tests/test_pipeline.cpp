// The scan and replay jobs end to end: the simulator's part on a tilted turntable, captured
// through its fake GigE Vision camera and the real Aravis client, decoded and denoised view
// by view while the next is captured, registered, merged and simplified; recorded at the
// same time and replayed to the same cloud; bad recordings refused by name.
#include <gtest/gtest.h>

#include <filesystem>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/io.hpp"
#include "core/recording.hpp"
#include "pipeline/merge.hpp"
#include "pipeline/scan.hpp"
#include "sim/rig.hpp"
#include "sim_support.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;
namespace fs = std::filesystem;

namespace {
// The default rig's part, tilted table and projector, seen by a 640 x 512 camera (fast), 4 stops.
sim::Rig small_rig() {
  sim::Rig rig = sim::load_rig(SCANPIPE_CONFIG_DIR "/sim.yaml");
  set_camera(rig, 640, 512, 1500);
  sim::set_turntable_run(rig, 4);
  return rig;
}

// A scan of the small rig recorded into `dir`, its fake camera on loopback alias `alias`.
ScanOptions recorded(const std::string& dir, int alias) {
  ScanOptions o;
  o.record = dir;
  o.capture.sim_address = loopback_alias(alias);
  return o;
}
}  // namespace

TEST(Pipeline, AScanThroughTheFakeCameraIsRecordedAndReplayedToTheSameCloud) {
  Scratch s;
  const sim::Rig rig = small_rig();
  ScanOptions o = recorded(s.path("rec"), 60);
  o.frame_queue = 8;  // less than a view's frames: the capture must wait for the decoder, not drop
  const ScanResult r = scan(rig, "small rig", o);
  const std::size_t per_view = pattern_frames(rig.patterns).size();
  ASSERT_EQ(r.views.size(), 4u);
  EXPECT_EQ(r.frames, 4 * per_view);
  EXPECT_LE(r.max_frames_queued, o.frame_queue);
  for (const auto& v : r.views) {
    EXPECT_EQ(v.frames, per_view);
    EXPECT_GT(v.points, 10000u) << "view " << v.view;
  }
  std::size_t accepted = 0;
  for (const auto& p : r.merge.registration.pairs) accepted += p.accepted;
  EXPECT_GE(accepted, 4u) << "the ring of four at least";
  EXPECT_TRUE(r.merge.registration.joint_converged);
  ASSERT_TRUE(r.accuracy && r.best_view_accuracy);
  std::printf("scan: %zu points merged, %zu kept, mean distance to the part %.4f mm (%.4f%% of the diagonal), best view %.4f mm; "
              "%.2f s after the last frame\n",
              r.merge.merged.size(), r.merge.reduced.size(), r.accuracy->mean, 100 * r.accuracy->mean / r.accuracy->diagonal,
              r.best_view_accuracy->mean, r.final_seconds);
  EXPECT_LT(r.accuracy->mean / r.accuracy->diagonal, 0.001);
  EXPECT_NEAR(static_cast<double>(r.merge.reduced.size()), 0.1 * static_cast<double>(r.merge.merged.size()), 0.006 * r.merge.merged.size());
  // The recording is complete and replays to the same cloud: the same frames, the same stages.
  const Manifest m = read_manifest(s.path("rec"));
  EXPECT_TRUE(m.complete);
  EXPECT_EQ(m.views.size(), 4u);
  const ScanResult back = replay(s.path("rec"), ScanOptions{});
  EXPECT_EQ(back.merge.merged.size(), r.merge.merged.size());
  EXPECT_EQ(back.merge.reduced.size(), r.merge.reduced.size());
  // Registered the same way, as the views came: the same poses (but for the last bits of
  // parallel sums) and so the same distance to the part.
  ASSERT_EQ(back.merge.registration.poses.size(), r.merge.registration.poses.size());
  for (std::size_t v = 0; v < r.merge.registration.poses.size(); ++v)
    EXPECT_LT(rotation_between_deg(back.merge.registration.poses[v].world_from_view, r.merge.registration.poses[v].world_from_view), 1e-6) << "view " << v;
  ASSERT_TRUE(back.accuracy);
  EXPECT_NEAR(back.accuracy->mean, r.accuracy->mean, 1e-6);
  EXPECT_GT(back.merge.registration.incremental_seconds, 0) << "the replay's pairs aligned as its views came";
  const nlohmann::json j = scan_report(back, ScanOptions{});
  for (const char* key : {"parameters", "views", "seconds", "registration", "simplification", "accuracy", "best_single_view_accuracy", "unfused_accuracy"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["simplification"]["kept"], back.merge.reduced.size());
  EXPECT_EQ(j["low_quality_left_out"], back.merge.left_out.size());
  EXPECT_EQ(j["parameters"]["min_quality"], ScanOptions{}.merge.min_quality);
  EXPECT_EQ(j["parameters"]["normal_window"], 0) << "a scan's normals are the grid triangles unless told otherwise";
  EXPECT_EQ(j["parameters"]["pair_normal_agreement_deg"], 20.0) << "a scan's joint pairs agree in normal next to a crease";
  EXPECT_EQ(j["parameters"]["refit_registration_normals"], true) << "and it registers with normals refitted after the denoise";
  for (const auto& v : j["views"]) EXPECT_EQ(v["normal_window"], 0);
  EXPECT_EQ(back.merge.left_out.size(), back.merge.left_out.view_ids.size());
  // The merge's steps, each timed; together no longer than the merge and simplification.
  double steps = 0;
  for (const char* step : {"transform", "low_quality", "simplify", "fuse"}) {
    EXPECT_GT(j["seconds"]["merge"][step].get<double>(), 0) << step;
    steps += j["seconds"]["merge"][step].get<double>();
  }
  EXPECT_LE(steps, j["seconds"]["merge_and_simplify"].get<double>());
  // The window chosen from the data: each view reports the radius its normals took.
  ScanOptions windowed;
  windowed.normals.grid_radius = -1;
  const ScanResult w = replay(s.path("rec"), windowed);
  const nlohmann::json jw = scan_report(w, windowed);
  EXPECT_EQ(jw["parameters"]["normal_window"], "auto");
  for (const auto& v : w.views) {
    EXPECT_GE(v.normal_window, 0);
    EXPECT_LE(v.normal_window, windowed.normals.grid_max_radius);
  }
  ASSERT_TRUE(w.accuracy);
  EXPECT_LT(w.accuracy->mean / w.accuracy->diagonal, 0.001);
}

TEST(Pipeline, AScanRegistersWithoutTheFinalPassAMergeWithIt) {
  // After a scan's last frame every second counts and the final pass did not change its
  // cloud (docs/pipeline.md); a merge, offline, takes the more accurate poses.
  EXPECT_EQ(ScanOptions{}.merge.registration.final_samples, 0u);
  EXPECT_GT(MergeOptions{}.registration.final_samples, MergeOptions{}.registration.global_samples);
}

TEST(Pipeline, TwoViewsThroughEveryStageButRegistration) {
  // The stages and their queues on a short run with the poses taken as given: what the
  // sanitizer builds run (registration alone takes minutes there; its own tests cover it).
  sim::Rig rig = small_rig();
  sim::set_turntable_run(rig, 2);
  ScanOptions o;
  o.capture.sim_address = loopback_alias(63);
  o.frame_queue = 4;
  o.merge.register_views = false;
  const ScanResult r = scan(rig, "small rig", o);
  ASSERT_EQ(r.views.size(), 2u);
  EXPECT_EQ(r.frames, 2 * pattern_frames(rig.patterns).size());
  EXPECT_LE(r.max_frames_queued, 4u);
  EXPECT_GT(r.merge.reduced.size(), 1000u);
  ASSERT_TRUE(r.accuracy.has_value());
  EXPECT_LT(r.accuracy->mean / r.accuracy->diagonal, 0.001) << "the true poses, given";
  ASSERT_TRUE(r.unfused_accuracy.has_value());
  std::printf("two views: kept points %.4f mm from the part as measured, %.4f mm fused\n", r.unfused_accuracy->mean, r.accuracy->mean);
  EXPECT_LT(r.accuracy->mean, r.unfused_accuracy->mean) << "the fusion brings the kept points nearer the part";
}

TEST(Pipeline, TheScanCommandWritesTheCloudItsReportAndPoses) {
  Scratch s;
  write_text(s.path("rig.yaml"),
             "camera: {width: 640, height: 512, fx: 1500, fy: 1500}\n"
             "projector: {width: 640, height: 400, fx: 1100, fy: 1100, pose: {translation: [150, 0, 0], rotation_deg: [0, -16.7, 0]}}\n"
             "turntable: {axis_point: [0, 0, 500], axis_direction: [0, -0.7071068, -0.7071068]}\n"
             "scene: {mesh: 'builtin:part', pose: {rotation_deg: [-45, 0, 0]}}\n");
  const RunResult r = run_scanpipe("scan --rig " + s.path("rig.yaml") + " --turntable 4 --target 5000 --sim-address " + loopback_alias(62) +
                                   " -o " + s.path("part.ply") + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["views"].size(), 4u);
  EXPECT_NEAR(j["kept"].get<double>(), 5000, 250);
  EXPECT_TRUE(j.contains("capture")) << "the camera and its stream's counters";
  // Progress as JSON lines on stderr: each view's capture and its processed cloud, then
  // registration and the simplification.
  for (const char* step : {"\"capture view 1/4\"", "\"capture view 4/4\"", "\"view 4/4 ready\"", "\"register\""})
    EXPECT_NE(r.err.find(step), std::string::npos) << step << " in " << r.err.substr(0, 2000);
  const auto report = nlohmann::json::parse(read_text(s.path("part.report.json")));
  EXPECT_EQ(report["kept"], j["kept"]);
  EXPECT_EQ(read_poses(s.path("part.poses.yaml"), 4).size(), 4u);
  // The run's parameters in the cloud's header, where MeshLab and CloudCompare show them.
  const std::string ply = read_text(s.path("part.ply"));
  const std::string header = ply.substr(0, ply.find("end_header"));
  EXPECT_NE(header.find("comment scanpipe scan of " + s.path("rig.yaml")), std::string::npos) << header;
  EXPECT_NE(header.find("comment parameters {"), std::string::npos) << header;
  EXPECT_NE(header.find("\"normal_tolerance\":0.3"), std::string::npos) << header;
  // The pictures, and the page that shows them with the tables: every picture it names is
  // there and shows the part (not a blank frame).
  const std::string html = read_text(s.path("part.html"));
  for (const char* name : {"part.png", "part_views.png", "part_error.png"}) {
    EXPECT_NE(html.find(std::string("src=\"") + name + "\""), std::string::npos) << name;
    const cv::Mat img = cv::imread(s.path(name));
    ASSERT_FALSE(img.empty()) << name;
    EXPECT_EQ(img.cols, 960);
    cv::Mat gray;
    cv::cvtColor(img, gray, cv::COLOR_BGR2GRAY);
    EXPECT_GT(cv::countNonZero(gray < 250), 20000) << name << ": the part covers part of the frame";
  }
  for (const char* table : {"Registration pairs", "Table 1", "Accuracy against the true part", "Views"})
    EXPECT_NE(html.find(table), std::string::npos) << table;
  // Two ways to say how much to keep is a usage error; nothing is written.
  const RunResult both = run_scanpipe("scan --rig " + s.path("rig.yaml") + " --target 10 --ratio 0.1 -o " + s.path("x.ply"));
  EXPECT_EQ(both.exit_code, 2);
  EXPECT_FALSE(fs::exists(s.path("x.ply")));
  // An output the run could not write is refused before the capture, not after it.
  for (const std::string& out : {s.path("missing/x.ply"), s.path("x.ply2")}) {
    const RunResult early = run_scanpipe("scan --rig " + s.path("rig.yaml") + " --turntable 4 --sim-address " + loopback_alias(62) + " -o " + out +
                                         " --json");
    EXPECT_EQ(early.exit_code, 1) << out;
    EXPECT_NE(early.err.find(out), std::string::npos) << early.err;
    EXPECT_EQ(early.err.find("capture view"), std::string::npos) << early.err.substr(0, 2000);
  }
}

TEST(Pipeline, RenderDrawsACloudByEachColouringAndRefusesWhatItCannotDraw) {
  Scratch s;
  ASSERT_EQ(run_scanpipe("sample " + data_file("meshes/fandisk.off") + " -n 40000 --seed 1 -o " + s.path("dense.ply")).exit_code, 0);
  ASSERT_EQ(run_scanpipe("simplify " + s.path("dense.ply") + " --target 4000 --normal-tol 0.3 -o " + s.path("few.ply")).exit_code, 0);
  for (const std::string color : {"shade", "normal"}) {
    const RunResult r = run_scanpipe("render " + s.path("dense.ply") + " -o " + s.path(color + ".png") + " --color " + color + " --width 400 --height 300");
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const cv::Mat img = cv::imread(s.path(color + ".png"));
    ASSERT_EQ(img.cols, 400);
    ASSERT_EQ(img.rows, 300);
  }
  // Error: the dense cloud against its own simplification; red where a point is far from
  // the nearest kept point's tangent plane (sharp edges), blue where it lies on it.
  const RunResult e = run_scanpipe("render " + s.path("dense.ply") + " -o " + s.path("error.png") + " --color error --against " + s.path("few.ply") + " --json");
  ASSERT_EQ(e.exit_code, 0) << e.err;
  EXPECT_GT(nlohmann::json::parse(e.out)["error_scale"].get<double>(), 0);
  const cv::Mat img = cv::imread(s.path("error.png"));
  std::size_t blue = 0, red = 0;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
      blue += p[0] > 100 && p[2] < 60;
      red += p[2] > 100 && p[0] < 60;
    }
  EXPECT_GT(blue, 500u);
  EXPECT_GT(red, 50u);
  const RunResult view = run_scanpipe("render " + s.path("dense.ply") + " -o " + s.path("view.png") + " --color view");
  EXPECT_EQ(view.exit_code, 1);
  EXPECT_NE(view.err.find("dense.ply"), std::string::npos) << view.err;
  EXPECT_NE(view.err.find("no view ids"), std::string::npos) << view.err;
  EXPECT_FALSE(fs::exists(s.path("view.png")));
  EXPECT_EQ(run_scanpipe("render " + s.path("dense.ply") + " -o " + s.path("x.png") + " --color error").exit_code, 2) << "error needs --against";
}

TEST(Pipeline, ABrokenFrameEndsTheReplayNamingItAndWritesNothing) {
  Scratch s;
  scan(small_rig(), "small rig", recorded(s.path("rec"), 61));
  const RunResult ok = run_scanpipe("replay " + s.path("rec") + " -o " + s.path("part.ply") + " --json");
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  const auto j = nlohmann::json::parse(ok.out);
  EXPECT_TRUE(fs::exists(s.path("part.ply")));
  EXPECT_TRUE(fs::exists(s.path("part.report.json")));
  EXPECT_TRUE(fs::exists(s.path("part.poses.yaml")));
  EXPECT_EQ(read_cloud(s.path("part.ply")).size(), j["kept"].get<std::size_t>());
  // View 2's fifth frame cut short: the replay names the file; no cloud under the final name.
  const Manifest m = read_manifest(s.path("rec"));
  const std::string frame = s.path("rec") + "/" + m.views[2].frames[4].file;
  fs::resize_file(frame, fs::file_size(frame) / 2);
  const RunResult bad = run_scanpipe("replay " + s.path("rec") + " -o " + s.path("bad.ply"));
  EXPECT_EQ(bad.exit_code, 1) << bad.err;
  EXPECT_NE(bad.err.find(m.views[2].frames[4].file), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(s.path("bad.ply")));
  EXPECT_FALSE(fs::exists(s.path("bad.report.json")));
}
