// The `scanpipe` command end to end: help, exit codes, JSON output, configuration files.
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <nlohmann/json.hpp>

#include "core/io.hpp"
#include "core/recording.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;
using nlohmann::json;

TEST(Cli, HelpListsSubcommandsAndExitsZero) {
  const RunResult r = run_scanpipe("--help");
  EXPECT_EQ(r.exit_code, 0);
  for (const char* sub : {"info", "convert", "sample", "normals", "simplify"}) EXPECT_NE(r.out.find(sub), std::string::npos) << sub;
  const RunResult s = run_scanpipe("simplify --help");
  EXPECT_EQ(s.exit_code, 0);
  for (const char* opt : {"--interval", "--normal-tol", "--target", "--init", "--boundary", "--report"})
    EXPECT_NE(s.out.find(opt), std::string::npos) << opt;
}

TEST(Cli, UsageErrorsExitTwo) {
  EXPECT_EQ(run_scanpipe("").exit_code, 2);
  EXPECT_EQ(run_scanpipe("frobnicate").exit_code, 2);
  EXPECT_EQ(run_scanpipe("info").exit_code, 2);
  EXPECT_EQ(run_scanpipe("info /nonexistent.ply").exit_code, 2);
  EXPECT_EQ(run_scanpipe("sample " + data_file("meshes/fandisk.off") + " -n 0 -o /tmp/x.ply").exit_code, 2);
  const RunResult r = run_scanpipe("simplify " + data_file("points_3/kitten.xyz") + " -o /tmp/k.ply --interval -1 --normal-tol 0.3");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--interval"), std::string::npos) << r.err;
  const RunResult nt = run_scanpipe("simplify " + data_file("points_3/kitten.xyz") + " -o /tmp/k.ply --interval 0.01 --normal-tol 4");
  EXPECT_EQ(nt.exit_code, 2);
  const RunResult none = run_scanpipe("simplify " + data_file("points_3/kitten.xyz") + " -o /tmp/k.ply --normal-tol 0.3");
  EXPECT_EQ(none.exit_code, 2);
  EXPECT_NE(none.err.find("--interval"), std::string::npos) << none.err;
  for (const std::string& job : std::vector<std::string>{"replay /tmp", "normals " + data_file("points_3/kitten.xyz")})
    for (const char* window : {"21", "-1", "2x", "big"}) {
      const RunResult w = run_scanpipe(job + " --normal-window " + window + " -o /tmp/w.ply");
      EXPECT_EQ(w.exit_code, 2) << job << " " << window;
      EXPECT_NE(w.err.find("--normal-window"), std::string::npos) << w.err;
      EXPECT_NE(w.err.find("0 to 20"), std::string::npos) << w.err;
    }
  for (const char* job : {"replay /tmp", "merge --recording /tmp", "scan"})
    for (const char* angle : {"-5", "95", "x"}) {
      const RunResult w = run_scanpipe(std::string(job) + " --pair-normal-agreement " + angle + " -o /tmp/w.ply");
      EXPECT_EQ(w.exit_code, 2) << job << " " << angle;
      EXPECT_NE(w.err.find("--pair-normal-agreement"), std::string::npos) << w.err;
    }
}

// A point count or a share alone is enough: NT has a default in the paper's range, which
// --help states.
TEST(Cli, SimplifyToACountOrAShareWithTheDefaultNormalTolerance) {
  const RunResult help = run_scanpipe("simplify --help");
  EXPECT_NE(help.out.find("0.2-0.4"), std::string::npos) << help.out;
  EXPECT_NE(help.out.find("default 0.3"), std::string::npos) << help.out;
  Scratch s;
  const std::string in = data_file("points_3/kitten.xyz");
  const std::size_t n = read_cloud(in).size();
  const RunResult t = run_scanpipe("simplify " + in + " -o " + s.path("t.ply") + " --target 2000");
  ASSERT_EQ(t.exit_code, 0) << t.err;
  EXPECT_NEAR(static_cast<double>(read_cloud(s.path("t.ply")).size()), 2000.0, 20.0);
  for (const std::string ratio : {"10%", "0.1"}) {
    const RunResult r = run_scanpipe("simplify " + in + " -o " + s.path("r.ply") + " --ratio " + ratio);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NEAR(static_cast<double>(read_cloud(s.path("r.ply")).size()), 0.1 * static_cast<double>(n), 0.001 * static_cast<double>(n) + 1)
        << ratio;
  }
  // The report says how many points the count fill added, apart from the paper's Table 1;
  // --count-fill 0 leaves the count to DT alone.
  for (const char* fill : {"", " --count-fill 0"}) {
    const RunResult r = run_scanpipe("--json simplify " + in + " -o " + s.path("f.ply") + " --target 2000" + fill);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const json j = json::parse(r.out);
    const std::size_t filled = j["target"]["filled"].get<std::size_t>();
    EXPECT_EQ(filled, j["table1"]["added_by_count_fill"].get<std::size_t>());
    const std::size_t trimmed = j["target"]["trimmed"].get<std::size_t>();
    EXPECT_EQ(trimmed, j["table1"]["removed_by_count_fill"].get<std::size_t>());
    EXPECT_EQ(read_cloud(s.path("f.ply")).size() + trimmed, j["table1"]["kept_after_refinement"].get<std::size_t>() + filled);
    if (*fill) {
      EXPECT_EQ(filled, 0u);
      EXPECT_EQ(j["options"]["count_fill"].get<double>(), 0.0);
    } else {
      EXPECT_GT(j["options"]["count_fill"].get<double>(), 0.0);  // the default mode fills
    }
  }
}

// --refine-depth chooses which clusters the refinement thins: the default mode's 2, the
// paper's 3 (depth > 2) keeping every leaf of a cluster split twice, so more points at
// the same DT; the report names the depth used.
TEST(Cli, RefineDepthSetsWhichClustersAreThinned) {
  Scratch s;
  const std::string in = data_file("points_3/kitten.xyz");
  auto kept = [&](const std::string& extra, int depth) {
    const RunResult r = run_scanpipe("--json simplify " + in + " -o " + s.path("d.ply") + " --interval 0.05" + extra);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    const json j = json::parse(r.out);
    EXPECT_EQ(j["options"]["refine_min_depth"].get<int>(), depth) << extra;
    return read_cloud(s.path("d.ply")).size();
  };
  const std::size_t two = kept("", 2), three = kept(" --refine-depth 3", 3);
  EXPECT_GT(three, two);
  EXPECT_EQ(kept(" --mode paper", 3), kept(" --mode paper --refine-depth 3", 3));
  EXPECT_EQ(run_scanpipe("simplify " + in + " -o " + s.path("d.ply") + " --interval 0.05 --refine-depth 0").exit_code, 2);
  EXPECT_EQ(run_scanpipe("simplify " + in + " -o " + s.path("d.ply") + " --interval 0.05 --method voxel --refine-depth 3").exit_code, 2);
}

TEST(Cli, CoverageOptionsWithThePapersRefinementAreRefused) {
  // The paper's refinement keeps at most four leaves: a coverage spacing or grading given
  // with it would be silently ignored, so it is a usage error naming the option.
  Scratch s;
  const std::string run = "simplify " + data_file("points_3/kitten.xyz") + " -o " + s.path("d.ply") + " --interval 0.05";
  for (const std::string extra : {" --mode paper --coverage-spacing 0.4", " --refine paper --coverage-grading 0.5", " --mode paper --coverage-grading 0.5"}) {
    const RunResult r = run_scanpipe(run + extra);
    EXPECT_EQ(r.exit_code, 2) << extra;
    EXPECT_NE(r.err.find(extra.find("grading") != std::string::npos ? "--coverage-grading" : "--coverage-spacing"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("coverage refinement"), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(s.path("d.ply")));
  }
  const RunResult ok = run_scanpipe(run + " --mode paper --refine coverage --coverage-spacing 0.4");
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
}

TEST(Cli, BadFileExitsOneNamingTheFile) {
  Scratch s;
  write_text(s.path("bad.ply"), "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n");
  const RunResult r = run_scanpipe("info " + s.path("bad.ply"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find(s.path("bad.ply")), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("no vertex property 'y'"), std::string::npos) << r.err;
}

TEST(Cli, InfoJson) {
  const RunResult r = run_scanpipe("--json info " + data_file("meshes/fandisk.off"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["points"], 6475);
  EXPECT_EQ(j["triangles"], 12946);
  EXPECT_EQ(j["organized"], false);
  EXPECT_GT(j["bounding_box"]["diagonal"].get<double>(), 1.0);
}

TEST(Cli, SampleNormalsConvertSimplifyPipeline) {
  Scratch s;
  const std::string dense = s.path("dense.ply"), bare = s.path("bare.xyz"), withn = s.path("n.pcd"), out = s.path("simple.ply");
  ASSERT_EQ(run_scanpipe("sample " + data_file("meshes/fandisk.off") + " -n 20000 -o " + dense).exit_code, 0);
  EXPECT_EQ(read_cloud(dense).size(), 20000u);
  // XYZ without normals, then normals re-estimated.
  PointCloud c = read_cloud(dense);
  c.normals.clear();
  c.extras.clear();
  write_cloud(bare, c);
  const RunResult n = run_scanpipe("--json normals " + bare + " -o " + withn + " --k 12");
  ASSERT_EQ(n.exit_code, 0) << n.err;
  EXPECT_EQ(json::parse(n.out)["orientation"], "propagation");
  EXPECT_TRUE(read_cloud(withn).has_normals());
  ASSERT_EQ(run_scanpipe("convert " + withn + " " + s.path("n.ply") + " --ascii").exit_code, 0);
  const std::string report = s.path("report.json");
  const RunResult r = run_scanpipe("--json simplify " + dense + " -o " + out + " --interval 0.03 --normal-tol 0.3 --report " + report);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  const json file = json::parse(read_text(report));
  EXPECT_EQ(j["table1"], file["table1"]);
  const PointCloud simple = read_cloud(out);
  EXPECT_EQ(simple.size(), j["table1"]["kept_after_refinement"].get<std::size_t>());
  EXPECT_NE(simple.extra("face_index"), nullptr);  // attributes carried through
  for (const char* step : {"initialization", "boundary", "subdivision", "refinement"})
    EXPECT_TRUE(j["table2_seconds"].contains(step)) << step;
}

TEST(Cli, ConfigFileValuesAndErrorsNameTheKey) {
  Scratch s;
  const std::string dense = s.path("dense.ply");
  ASSERT_EQ(run_scanpipe("sample " + data_file("meshes/fandisk.off") + " -n 5000 -o " + dense).exit_code, 0);
  write_text(s.path("job.yaml"), "threads: 1\nsimplify:\n  interval: 0.05\n  normal-tol: 0.3\n  init: marking\n");
  const RunResult ok = run_scanpipe("--json --config " + s.path("job.yaml") + " simplify " + dense + " -o " + s.path("o.ply"));
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  const json j = json::parse(ok.out);
  EXPECT_EQ(j["options"]["space_interval"], 0.05);
  EXPECT_EQ(j["options"]["init"], "marking");
  // The command line wins over the file.
  const RunResult cli = run_scanpipe("--json --config " + s.path("job.yaml") + " simplify " + dense + " -o " + s.path("o.ply") + " --interval 0.04");
  EXPECT_EQ(json::parse(cli.out)["options"]["space_interval"], 0.04);

  write_text(s.path("typo.yaml"), "simplify:\n  intervall: 0.05\n");
  const RunResult typo = run_scanpipe("--config " + s.path("typo.yaml") + " simplify " + dense + " -o " + s.path("o.ply"));
  EXPECT_EQ(typo.exit_code, 2);
  EXPECT_NE(typo.err.find("simplify.intervall"), std::string::npos) << typo.err;
  EXPECT_NE(typo.err.find("line 2"), std::string::npos) << typo.err;
  write_text(s.path("value.yaml"), "simplify:\n  interval: 0.05\n  normal-tol: lots\n");
  const RunResult value = run_scanpipe("--config " + s.path("value.yaml") + " simplify " + dense + " -o " + s.path("o.ply"));
  EXPECT_EQ(value.exit_code, 2);
  EXPECT_NE(value.err.find("simplify.normal-tol"), std::string::npos) << value.err;
  EXPECT_NE(value.err.find("value.yaml"), std::string::npos) << value.err;
  write_text(s.path("syntax.yaml"), "simplify: [\n");
  const RunResult syntax = run_scanpipe("--config " + s.path("syntax.yaml") + " info " + dense);
  EXPECT_EQ(syntax.exit_code, 2);
  EXPECT_NE(syntax.err.find("syntax.yaml"), std::string::npos) << syntax.err;
}

TEST(Cli, FailedSimplifyLeavesNoOutput) {
  Scratch s;
  write_text(s.path("empty.xyz"), "# nothing\n");
  const RunResult r = run_scanpipe("simplify " + s.path("empty.xyz") + " -o " + s.path("o.ply") + " --interval 0.1 --normal-tol 0.3");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("no points"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(s.path("o.ply")));
}

TEST(Cli, EvalBaselinesAndDenoising) {
  Scratch s;
  const std::string dense = s.path("dense.ply");
  ASSERT_EQ(run_scanpipe("sample " + data_file("meshes/fandisk.off") + " -n 30000 --noise 0.001 -o " + dense).exit_code, 0);
  for (const char* method : {"voxel", "grid3d", "hierarchy", "random"}) {
    const RunResult r = run_scanpipe("--json simplify " + dense + " -o " + s.path("b.ply") + " --method " + method + " --target 3000");
    ASSERT_EQ(r.exit_code, 0) << method << ": " << r.err;
    EXPECT_NEAR(json::parse(r.out)["kept"].get<double>(), 3000, 30) << method;
  }
  const RunResult k = run_scanpipe("--json simplify " + dense + " -o " + s.path("k.ply") +
                                   " --target 3000 --normal-tol 0.3 --denoise --outliers");
  ASSERT_EQ(k.exit_code, 0) << k.err;
  const json kj = json::parse(k.out);
  EXPECT_TRUE(kj["preprocessing"].contains("bilateral"));
  EXPECT_TRUE(kj["preprocessing"].contains("outliers_removed"));
  const RunResult e = run_scanpipe("--json eval " + dense + " " + s.path("k.ply") + " --mesh-out " + s.path("tri.ply"));
  ASSERT_EQ(e.exit_code, 0) << e.err;
  const json ej = json::parse(e.out);
  EXPECT_NEAR(ej["simplified_points"].get<double>(), 3000, 30);
  EXPECT_GT(ej["delta_avg"].get<double>(), 0);
  EXPECT_GE(ej["delta_max"].get<double>(), ej["delta_avg"].get<double>());
  EXPECT_LT(ej["relative"]["delta_avg"].get<double>(), 0.01);
  EXPECT_EQ(read_mesh(s.path("tri.ply")).triangles.size(), ej["triangles"].get<std::size_t>());
  EXPECT_EQ(run_scanpipe("simplify " + dense + " -o " + s.path("r.ply") + " --method random").exit_code, 2);
}

TEST(Cli, SimRenderWritesARecording) {
  Scratch s;
  write_text(s.path("rig.yaml"),
             "camera: {width: 160, height: 128, fx: 400, fy: 400}\n"
             "projector: {width: 128, height: 80, fx: 300, fy: 300, pose: {translation: [100, 0, 0], rotation_deg: [0, -11.3, 0]}}\n"
             "turntable: {angles_deg: [0, 25]}\n"
             "patterns: {phase_steps: 3, phase_period: 12}\n");
  const RunResult r = run_scanpipe("--json sim render --rig " + s.path("rig.yaml") + " -o " + s.path("rec"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["views"], 2);
  const Manifest m = read_manifest(s.path("rec"));
  ASSERT_EQ(m.views.size(), 2u);
  EXPECT_EQ(m.views[0].frames.size(), 2u + 2 * 7 + 3);  // white, black, 7 Gray bits with inverses, 3 phases
  EXPECT_EQ(m.views[1].frames[0].pattern, "white");
  EXPECT_NEAR(m.R(0, 0), std::cos(11.3 * 3.14159265358979 / 180), 1e-9);
  int w = 0, h = 0;
  const auto px = read_frame(s.path("rec") + "/" + m.views[1].frames[5].file, w, h);
  EXPECT_EQ(w, 160);
  EXPECT_EQ(h, 128);
  EXPECT_EQ(px.size(), 160u * 128u);
  const PointCloud truth = read_cloud(s.path("rec") + "/" + m.views[0].truth);
  EXPECT_TRUE(truth.organized());
  EXPECT_NE(truth.extra("proj_u"), nullptr);
  EXPECT_GT(truth.size(), 1000u);
  // The recording decodes into an organized cloud.
  const RunResult rec = run_scanpipe("--json reconstruct " + s.path("rec") + "/view_001 -o " + s.path("v1.ply") + " --maps " + s.path("maps"));
  ASSERT_EQ(rec.exit_code, 0) << rec.err;
  const json rj = json::parse(rec.out);
  EXPECT_EQ(rj["view"], 1);
  // Every pixel is counted under one reason; the valid ones are the points (before the depth range).
  std::size_t counted = 0;
  for (const auto& [reason, count] : rj["pixels"].items()) counted += count.get<std::size_t>();
  EXPECT_EQ(counted, 160u * 128u);
  EXPECT_GE(rj["pixels"]["valid"].get<std::size_t>(), rj["points"].get<std::size_t>());
  EXPECT_GT(rj["pixels"]["shadow"].get<std::size_t>(), 0u);
  for (const char* map : {"column.png", "reasons.png", "quality.png"}) {
    const cv::Mat img = cv::imread(s.path("maps") + "/" + map, cv::IMREAD_COLOR);
    ASSERT_FALSE(img.empty()) << map;
    EXPECT_EQ(img.cols, 160);
    EXPECT_EQ(img.rows, 128);
  }
  const PointCloud v1 = read_cloud(s.path("v1.ply"));
  EXPECT_TRUE(v1.organized());
  EXPECT_GT(v1.size(), 1000u);
  EXPECT_TRUE(v1.has_normals());
  // Its normals again, by the grid triangles and by a window: the command says which.
  for (const char* window : {"0", "2", "auto"}) {
    const RunResult n = run_scanpipe(std::string("--json normals ") + s.path("v1.ply") + " --normal-window " + window + " -o " + s.path("v1n.ply"));
    ASSERT_EQ(n.exit_code, 0) << n.err;
    const json nj = json::parse(n.out);
    EXPECT_EQ(nj["method"], std::string(window) == "0" ? "grid (Max 1999)" : "grid window") << window;
    if (std::string(window) == "2") {
      EXPECT_EQ(nj["normal_window"], 2);
    }
    EXPECT_GE(nj["normal_window"].get<int>(), 0) << window;
  }
  // A broken manifest is named, with its key.
  write_text(s.path("rec") + "/manifest.json", "{\"format\": \"scanpipe-recording-1\", \"software\": 3}");
  expect_error([&] { read_manifest(s.path("rec")); }, {"manifest.json", "key software"});
  // A bad rig file is a clear error naming the key.
  write_text(s.path("bad.yaml"), "camera: {bit_depth: 9}\n");
  const RunResult bad = run_scanpipe("sim render --rig " + s.path("bad.yaml") + " -o " + s.path("rec2"));
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("camera.bit_depth"), std::string::npos) << bad.err;
}

TEST(Cli, HeterodyneRecordingRoundTripsAndReconstructs) {
  Scratch s;
  const std::string rig =
      "camera: {width: 160, height: 128, fx: 400, fy: 400}\n"
      "projector: {width: 128, height: 80, fx: 300, fy: 300, pose: {translation: [100, 0, 0], rotation_deg: [0, -11.3, 0]}}\n"
      "turntable: {angles_deg: [0]}\n";
  // Periods 12 and 13.2 beat at 132 projector columns, enough for 128.
  write_text(s.path("rig.yaml"), rig + "patterns: {gray_columns: false, phase_steps: 4, phase_period: 12, heterodyne_periods: [13.2]}\n");
  const RunResult r = run_scanpipe("sim render --rig " + s.path("rig.yaml") + " -o " + s.path("rec"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Manifest m = read_manifest(s.path("rec"));
  EXPECT_EQ(m.patterns.heterodyne_periods, std::vector<double>{13.2});
  ASSERT_EQ(m.views[0].frames.size(), 2u + 2 * 4);
  EXPECT_EQ(m.views[0].frames.back().pattern, "phase-col-f1-3");
  // The same frames as PGM files (what a scan records), value for value.
  const RunResult pgm = run_scanpipe("sim render --frame-format pgm --rig " + s.path("rig.yaml") + " -o " + s.path("rec_pgm"));
  ASSERT_EQ(pgm.exit_code, 0) << pgm.err;
  const Manifest mp = read_manifest(s.path("rec_pgm"));
  ASSERT_EQ(mp.views[0].frames.size(), m.views[0].frames.size());
  for (std::size_t k = 0; k < m.views[0].frames.size(); ++k) {
    EXPECT_EQ(std::filesystem::path(mp.views[0].frames[k].file).extension(), ".pgm");
    EXPECT_EQ(read_recorded_frame(s.path("rec_pgm"), mp, 0, k), read_recorded_frame(s.path("rec"), m, 0, k)) << "frame " << k;
  }
  const RunResult rec = run_scanpipe("--json reconstruct " + s.path("rec") + "/view_000 -o " + s.path("v0.ply"));
  ASSERT_EQ(rec.exit_code, 0) << rec.err;
  EXPECT_GT(read_cloud(s.path("v0.ply")).size(), 1000u);
  // A measured response curve from a text file; a bad one is named with its line.
  write_text(s.path("response.txt"), "# projector levels 0, 0.25, 0.5, 0.75, 1\n0 0.06, 0.22\n0.53\n1\n");
  const RunResult fixed = run_scanpipe("reconstruct " + s.path("rec") + "/view_000 -o " + s.path("v0r.ply") + " --response " + s.path("response.txt"));
  ASSERT_EQ(fixed.exit_code, 0) << fixed.err;
  write_text(s.path("bad.txt"), "0\n0.2\nhalf\n1\n");
  const RunResult bad_curve = run_scanpipe("reconstruct " + s.path("rec") + "/view_000 -o " + s.path("v0b.ply") + " --response " + s.path("bad.txt"));
  EXPECT_EQ(bad_curve.exit_code, 1);
  EXPECT_NE(bad_curve.err.find("bad.txt"), std::string::npos) << bad_curve.err;
  EXPECT_NE(bad_curve.err.find("line 3"), std::string::npos) << bad_curve.err;
  write_text(s.path("falling.txt"), "0 0.5 0.4 1\n");
  const RunResult falling = run_scanpipe("reconstruct " + s.path("rec") + "/view_000 -o " + s.path("v0f.ply") + " --response " + s.path("falling.txt"));
  EXPECT_EQ(falling.exit_code, 1);
  EXPECT_NE(falling.err.find("response[2]"), std::string::npos) << falling.err;
  EXPECT_FALSE(std::filesystem::exists(s.path("v0f.ply")));
  // 12 and 14 beat at 84: too short to unwrap 128 columns, refused with the key.
  write_text(s.path("bad.yaml"), rig + "patterns: {gray_columns: false, heterodyne_periods: [14], phase_period: 12}\n");
  const RunResult bad = run_scanpipe("sim render --rig " + s.path("bad.yaml") + " -o " + s.path("rec2"));
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("patterns.heterodyne_periods"), std::string::npos) << bad.err;
  EXPECT_NE(bad.err.find("84.0"), std::string::npos) << bad.err;
}

TEST(Cli, GlobalOptionsAfterTheSubcommand) {
  const RunResult r = run_scanpipe("info " + data_file("meshes/fandisk.off") + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(r.out)["points"], 6475);
  const RunResult q = run_scanpipe("info " + data_file("meshes/fandisk.off") + " --threads 1 --quiet");
  EXPECT_EQ(q.exit_code, 0) << q.err;
}

TEST(Cli, TheDefaultRigIsFoundFromAnyFolder) {
  // The test runs in the build tree's tests/ folder, where no config/ lies: the default
  // rig is found from the executable's place, not the current folder.
  ASSERT_FALSE(std::filesystem::exists("config/sim.yaml"));
  Scratch s;
  const RunResult r = run_scanpipe("--json sim render -o " + s.path("rec"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(std::filesystem::path(json::parse(r.out)["rig"].get<std::string>()),
            std::filesystem::path(SCANPIPE_CONFIG_DIR) / "sim.yaml");
  EXPECT_EQ(read_manifest(s.path("rec")).views.size(), 3u);
}
