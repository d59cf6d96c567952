// The bad-input table, second half: recordings that contradict their manifest, and the
// faults of outputs that only a real run shows (a full disk, a read-only folder, SIGINT
// and SIGTERM mid-run, re-rendering over an existing recording). As in the first half,
// every row asserts the exit code, the message and that nothing was left behind.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <functional>
#include <map>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/io.hpp"
#include "core/recording.hpp"
#include "support.hpp"

namespace fs = std::filesystem;
using namespace scanpipe;
using namespace scanpipe::test;
using nlohmann::json;

namespace {


// A small rig: 320 x 256 camera, 2 views of the built-in part, 24 frames a view.
const char* kSmallRig =
    "camera: {width: 320, height: 256, fx: 750, fy: 750}\n"
    "projector: {width: 320, height: 200, fx: 550, fy: 550, pose: {translation: [150, 0, 0], rotation_deg: [0, -16.7, 0]}}\n"
    "turntable: {angles_deg: [0, 30]}\n"
    "patterns: {gray_columns: true, inverse: true, phase_steps: 4, phase_period: 16}\n";

// One rendered recording for the whole suite; each row works on a copy.
class Recordings : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    store_ = new Scratch;
    write_text(store_->path("small.yaml"), kSmallRig);
    const RunResult r = run_scanpipe("sim render --rig " + store_->path("small.yaml") + " -o " + store_->path("rec"));
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  static void TearDownTestSuite() {
    delete store_;
    store_ = nullptr;
  }
  static fs::path original() { return store_->dir() / "rec"; }

  // Copies the recording into `d`, lets `mutate` break it, runs reconstruct and checks.
  void expect_refused(const char* name, const std::function<void(const fs::path& rec)>& mutate, std::vector<std::string> message,
                      const std::string& extra = "") {
    SCOPED_TRACE(name);
    Scratch s;
    const fs::path rec = s.dir() / "rec";
    fs::copy(original(), rec, fs::copy_options::recursive);
    mutate(rec);
    const auto before = snapshot(s.dir());
    const RunResult r = run_scanpipe(fmt::format("reconstruct {}/view_000 -o {} {}", rec.string(), s.path("c.ply"), extra));
    EXPECT_EQ(r.exit_code, 1) << r.err;
    for (auto part : message) {
      for (std::size_t at; (at = part.find("{rec}")) != std::string::npos;) part.replace(at, 5, rec.string());
      EXPECT_NE(r.err.find(part), std::string::npos) << "'" << part << "' not in: " << r.err;
    }
    EXPECT_EQ(snapshot(s.dir()), before);
  }

  static json manifest(const fs::path& rec) { return json::parse(read_text((rec / "manifest.json").string())); }
  static void save(const fs::path& rec, const json& j) { write_text((rec / "manifest.json").string(), j.dump(1)); }
  static void edit(const fs::path& rec, const std::function<void(json&)>& f) {
    json j = manifest(rec);
    f(j);
    save(rec, j);
  }

 private:
  static inline Scratch* store_ = nullptr;
};

void write_png(const fs::path& p, const cv::Mat& m) { ASSERT_TRUE(cv::imwrite(p.string(), m)); }

// The command started as a child we can signal; stderr goes to `err`.
bool has_hidden_entry(const fs::path& dir) {
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string()[0] == '.') return true;
  return false;
}

}  // namespace

TEST_F(Recordings, FramesThatContradictTheManifest) {
  expect_refused("a missing frame", [](const fs::path& rec) { fs::remove(rec / "view_000/frame_003.png"); },
                 {"{rec}/view_000/frame_003.png", "view 0 frame 3", "missing"});
  expect_refused("a truncated frame", [](const fs::path& rec) { fs::resize_file(rec / "view_000/frame_005.png", 100); },
                 {"{rec}/view_000/frame_005.png", "view 0 frame 5", "not a readable PNG image: truncated"});
  expect_refused("a frame of the wrong size", [](const fs::path& rec) { write_png(rec / "view_000/frame_002.png", cv::Mat(128, 160, CV_8U, cv::Scalar(9))); },
                 {"{rec}/view_000/frame_002.png", "160 x 128 frame in a 320 x 256 recording"});
  expect_refused("a 16-bit frame in an 8-bit recording",
                 [](const fs::path& rec) { write_png(rec / "view_000/frame_001.png", cv::Mat(256, 320, CV_16U, cv::Scalar(9))); },
                 {"{rec}/view_000/frame_001.png", "view 0 frame 1", "a 16-bit image in a 8-bit recording"});
  expect_refused("a colour frame", [](const fs::path& rec) { write_png(rec / "view_000/frame_004.png", cv::Mat(256, 320, CV_8UC3, cv::Scalar(1, 2, 3))); },
                 {"{rec}/view_000/frame_004.png", "a colour image"});
  expect_refused("a value above the recording's depth",
                 [](const fs::path& rec) {
                   edit(rec, [](json& j) { j["bit_depth"] = 12; });
                   write_png(rec / "view_000/frame_000.png", cv::Mat(256, 320, CV_16U, cv::Scalar(5000)));
                 },
                 {"{rec}/view_000/frame_000.png", "holds the value 5000, above the 12-bit maximum 4095"});
  expect_refused("a frame that is no image", [](const fs::path& rec) { write_text((rec / "view_000/frame_006.png").string(), "hello"); },
                 {"{rec}/view_000/frame_006.png", "not a PNG image"});
}

TEST_F(Recordings, ManifestsThatContradictThemselves) {
  expect_refused("two frames naming one file",
                 [](const fs::path& rec) { edit(rec, [](json& j) { j["views"][0]["frames"][4]["file"] = j["views"][0]["frames"][3]["file"]; }); },
                 {"{rec}/manifest.json", "key views[0].frames[4].file", "named by another frame too"});
  expect_refused("a relabelled frame",
                 [](const fs::path& rec) { edit(rec, [](json& j) { j["views"][0]["frames"][2]["pattern"] = j["views"][0]["frames"][3]["pattern"]; }); },
                 {"{rec}/manifest.json", "key views[0].frames[2].pattern", "where the pattern set's frame 2 is"});
  expect_refused("a broken manifest", [](const fs::path& rec) { fs::resize_file(rec / "manifest.json", 200); },
                 {"{rec}/manifest.json", "not valid JSON"});
  expect_refused("a key given twice",
                 [](const fs::path& rec) {
                   std::string text = read_text((rec / "manifest.json").string());
                   text.insert(text.find('{') + 1, "\"bit_depth\": 8,");
                   write_text((rec / "manifest.json").string(), text);
                 },
                 {"{rec}/manifest.json", "key bit_depth", "given twice"});
  expect_refused("a zero camera matrix",
                 [](const fs::path& rec) { edit(rec, [](json& j) { j["camera"]["camera_matrix"] = json::array({{0, 0, 0}, {0, 0, 0}, {0, 0, 0}}); }); },
                 {"{rec}/manifest.json", "key camera.camera_matrix", "no pinhole camera matrix"});
  expect_refused("a zero baseline", [](const fs::path& rec) { edit(rec, [](json& j) { j["projector_from_camera"]["T"] = json::array({0, 0, 0}); }); },
                 {"{rec}/manifest.json", "key projector_from_camera.T", "no baseline"});
  expect_refused("a rotation that is none",
                 [](const fs::path& rec) { edit(rec, [](json& j) { j["projector_from_camera"]["R"][0][0] = 2.0; }); },
                 {"{rec}/manifest.json", "key projector_from_camera.R", "not a rotation"});
  expect_refused("a frame too few", [](const fs::path& rec) { edit(rec, [](json& j) { j["views"][0]["frames"].erase(23); }); },
                 {"{rec}/manifest.json", "key views[0].frames", "23 frames for a pattern set of 24"});
  expect_refused("a frame outside the recording",
                 [](const fs::path& rec) { edit(rec, [](json& j) { j["views"][0]["frames"][0]["file"] = "../elsewhere.png"; }); },
                 {"{rec}/manifest.json", "key views[0].frames[0].file", "leaves the recording"});
  expect_refused("views that are no list", [](const fs::path& rec) { edit(rec, [](json& j) { j["views"] = 3; }); },
                 {"{rec}/manifest.json", "key views", "must be a list"});
  expect_refused("a pattern set for another projector", [](const fs::path& rec) { edit(rec, [](json& j) { j["projector"]["width"] = 640; }); },
                 {"{rec}/manifest.json", "key patterns.width", "the pattern set is 320 x 200, the projector 640 x 200"});
  expect_refused("a depth of 7 bits", [](const fs::path& rec) { edit(rec, [](json& j) { j["bit_depth"] = 7; }); },
                 {"{rec}/manifest.json", "key bit_depth", "7 is not 8..16"});
  expect_refused("a depth in words", [](const fs::path& rec) { edit(rec, [](json& j) { j["bit_depth"] = "eight"; }); },
                 {"{rec}/manifest.json", "key bit_depth", "wrong type"});
  expect_refused("a view id given twice", [](const fs::path& rec) { edit(rec, [](json& j) { j["views"][1]["id"] = 0; }); },
                 {"{rec}/manifest.json", "key views[1].id", "view id 0 given twice"});
  expect_refused("a pose that is no rigid motion", [](const fs::path& rec) { edit(rec, [](json& j) { j["views"][0]["pose"][3][3] = 0; }); },
                 {"{rec}/manifest.json", "key views[0].pose", "not a rigid motion"});
}

TEST_F(Recordings, DegenerateCalibrationFilesAndMapsFolders) {
  Scratch s;
  const std::string calib = s.path("calib.yaml");
  write_text(calib,
             "%YAML:1.0\n---\ncamera_width: 320\ncamera_height: 256\nprojector_width: 320\nprojector_height: 200\n"
             "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [750, 0, 160, 0, 750, 128, 0, 0, 1]\n"
             "camera_distortion: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n  data: [0, 0, 0, 0, 0]\n"
             "projector_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [550, 0, 160, 0, 550, 100, 0, 0, 1]\n"
             "projector_distortion: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n  data: [0, 0, 0, 0, 0]\n"
             "R: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"
             "T: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [0, 0, 0]\n");
  const auto before = snapshot(s.dir());
  const RunResult r = run_scanpipe("reconstruct " + original().string() + "/view_000 -o " + s.path("c.ply") + " --calib " + calib);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find(calib + ": key T: is zero"), std::string::npos) << r.err;
  // Pictures into a folder whose parent is missing: refused before the work, no cloud.
  const RunResult m = run_scanpipe("reconstruct " + original().string() + "/view_000 -o " + s.path("c.ply") + " --maps " + s.path("no/maps"));
  EXPECT_EQ(m.exit_code, 1);
  EXPECT_NE(m.err.find(s.path("no/maps")), std::string::npos) << m.err;
  EXPECT_EQ(snapshot(s.dir()), before);
  // Into a new folder, and into an existing one that holds other things (kept).
  fs::create_directory(s.dir() / "mine");
  write_text(s.path("mine/notes.txt"), "keep");
  for (const char* maps : {"fresh", "mine"}) {
    const RunResult ok = run_scanpipe("reconstruct " + original().string() + "/view_000 -o " + s.path("c.ply") + " --maps " + s.path(maps));
    ASSERT_EQ(ok.exit_code, 0) << ok.err;
    for (const char* f : {"column.png", "reasons.png", "quality.png"}) EXPECT_TRUE(fs::exists(s.dir() / maps / f)) << maps << "/" << f;
  }
  EXPECT_EQ(read_text(s.path("mine/notes.txt")), "keep");
}

TEST_F(Recordings, ViewsThatAreNotThere) {
  Scratch s;
  const RunResult bad = run_scanpipe("reconstruct " + original().string() + " --view 5 -o " + s.path("c.ply"));
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("5 is not a view of the recording (2 views)"), std::string::npos) << bad.err;
  fs::create_directory(s.dir() / "view_x");
  const RunResult odd = run_scanpipe("reconstruct " + s.path("view_x") + " -o " + s.path("c.ply"));
  EXPECT_EQ(odd.exit_code, 1);
  EXPECT_NE(odd.err.find("neither a recording"), std::string::npos) << odd.err;
  EXPECT_FALSE(fs::exists(s.path("c.ply")));
}

TEST_F(Recordings, ReRenderingReplacesTheWholeRecordingOrNothing) {
  Scratch s;
  const fs::path rec = s.dir() / "rec";
  fs::copy(original(), rec, fs::copy_options::recursive);
  const auto old = snapshot(rec);
  // A failed re-render (the rig names a mesh that is not there) keeps the old one whole.
  write_text(s.path("broken.yaml"), std::string(kSmallRig) + "scene: {mesh: none.off}\n");
  const RunResult failed = run_scanpipe("sim render --rig " + s.path("broken.yaml") + " -o " + rec.string());
  EXPECT_EQ(failed.exit_code, 1) << failed.err;
  EXPECT_NE(failed.err.find("none.off"), std::string::npos) << failed.err;
  EXPECT_EQ(snapshot(rec), old);
  EXPECT_FALSE(has_hidden_entry(s.dir()));
  // A successful one with fewer views leaves no stale view of the old.
  std::string one = kSmallRig;
  one.replace(one.find("[0, 30]"), 7, "[10]");
  write_text(s.path("one.yaml"), one);
  const RunResult ok = run_scanpipe("sim render --rig " + s.path("one.yaml") + " -o " + rec.string());
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_FALSE(fs::exists(rec / "view_001"));
  EXPECT_EQ(read_manifest(rec.string()).views.size(), 1u);
  EXPECT_FALSE(has_hidden_entry(s.dir()));
}

TEST_F(Recordings, InterruptedReRenderKeepsTheOldRecording) {
  for (int sig : {SIGINT, SIGTERM}) {
    SCOPED_TRACE(sig == SIGINT ? "SIGINT" : "SIGTERM");
    Scratch s;
    const fs::path rec = s.dir() / "rec";
    fs::copy(original(), rec, fs::copy_options::recursive);
    const auto old = snapshot(rec);
    // Twelve views take seconds: long enough to interrupt mid-way.
    std::string many = kSmallRig;
    many.replace(many.find("[0, 30]"), 7, "[0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110]");
    write_text(s.path("many.yaml"), many);
    const pid_t pid = spawn({"sim", "render", "--rig", s.path("many.yaml"), "-o", rec.string()}, s.path("err"));
    // Under way once its staged folder holds a view.
    ASSERT_TRUE(wait_for([&] {
      for (const auto& e : fs::directory_iterator(s.dir()))
        if (e.path().filename().string()[0] == '.' && fs::exists(e.path() / "view_001")) return true;
      return false;
    }, 20));
    ::kill(pid, sig);
    EXPECT_EQ(wait_exit(pid), 128 + sig);
    EXPECT_NE(read_text(s.path("err")).find("interrupted"), std::string::npos) << read_text(s.path("err"));
    EXPECT_EQ(snapshot(rec), old);
    EXPECT_FALSE(has_hidden_entry(s.dir())) << "a temporary was left";
  }
}

TEST(OutputFaults, InterruptedConvertLeavesNothing) {
  Scratch s;
  ASSERT_EQ(run_scanpipe("sample " + data_file("meshes/fandisk.off") + " -n 3000000 -o " + s.path("big.ply")).exit_code, 0);
  const pid_t pid = spawn({"convert", s.path("big.ply"), s.path("big.xyz")}, s.path("err"));
  ASSERT_TRUE(wait_for([&] { return has_hidden_entry(s.dir()); }, 20)) << "the convert never started writing";
  ::kill(pid, SIGTERM);
  EXPECT_EQ(wait_exit(pid), 128 + SIGTERM);
  EXPECT_FALSE(fs::exists(s.path("big.xyz")));
  EXPECT_FALSE(has_hidden_entry(s.dir())) << "a temporary was left";
}

// A small tmpfs the test mounts (root only; CI runs as root).
class SmallMount {
 public:
  SmallMount(const fs::path& where, const std::string& options) : where_(where) {
    fs::create_directories(where);
    ok_ = ::mount("tmpfs", where.c_str(), "tmpfs", 0, options.c_str()) == 0;
  }
  ~SmallMount() {
    if (ok_) ::umount(where_.c_str());
  }
  bool ok() const { return ok_; }
  void read_only() { ::mount("tmpfs", where_.c_str(), "tmpfs", MS_REMOUNT | MS_RDONLY, nullptr); }

 private:
  fs::path where_;
  bool ok_ = false;
};

TEST(OutputFaults, FullDiskAndReadOnlyFolder) {
  Scratch s;
  ASSERT_EQ(run_scanpipe("sample " + data_file("meshes/fandisk.off") + " -n 20000 -o " + s.path("in.ply")).exit_code, 0);
  SmallMount small(s.dir() / "small", "size=64k");
  if (!small.ok()) GTEST_SKIP() << "mounting a tmpfs needs root";
  const RunResult full = run_scanpipe("convert " + s.path("in.ply") + " " + s.path("small/out.xyz"));
  EXPECT_EQ(full.exit_code, 1);
  EXPECT_NE(full.err.find(s.path("small/out.xyz")), std::string::npos) << full.err;
  EXPECT_NE(full.err.find("No space left on device"), std::string::npos) << full.err;
  EXPECT_TRUE(fs::is_empty(s.dir() / "small")) << "the full disk kept a partial file";
  small.read_only();
  const RunResult ro = run_scanpipe("simplify " + s.path("in.ply") + " -o " + s.path("small/o.ply") + " --interval 0.05 --normal-tol 0.3");
  EXPECT_EQ(ro.exit_code, 1);
  EXPECT_NE(ro.err.find("is not writable"), std::string::npos) << ro.err;
  EXPECT_NE(ro.err.find("Read-only file system"), std::string::npos) << ro.err;
}
