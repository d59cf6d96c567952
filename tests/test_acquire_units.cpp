// Acquisition's parts that need no camera: the DLPC350 protocol against byte transcripts
// (tests/data/dlpc350/, written by hand from the programmer's guide), pixel formats
// against hand-packed bytes, the rig file's capture: section, image folders, PGM frames.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "acquire/dlpc350.hpp"
#include "acquire/pixels.hpp"
#include "acquire/replay.hpp"
#include "acquire/sequencer.hpp"
#include "core/bounded_queue.hpp"
#include "core/recording.hpp"
#include "sim/rig.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;
namespace fs = std::filesystem;

namespace {

std::vector<std::uint8_t> hex_bytes(const std::string& line) {
  std::istringstream in(line);
  std::vector<std::uint8_t> out;
  std::string h;
  while (in >> h) out.push_back(static_cast<std::uint8_t>(std::stoul(h, nullptr, 16)));
  return out;
}

// A controller that answers from a transcript: each report the host writes must equal
// the next '>' line (zero-padded to 64 bytes); each read returns the next '<' line.
class TranscriptTransport final : public HidTransport {
 public:
  explicit TranscriptTransport(const std::string& text) {
    std::istringstream in(text);
    std::string line;
    while (std::getline(in, line)) {
      if (line.size() < 2 || (line[0] != '>' && line[0] != '<')) continue;
      steps_.push_back({line[0] == '>', hex_bytes(line.substr(1))});
    }
  }
  static TranscriptTransport from_file(const std::string& name) {
    return TranscriptTransport(read_text(std::string(SCANPIPE_TESTS_DIR) + "/data/dlpc350/" + name));
  }
  void write(const std::array<std::uint8_t, 64>& report) override {
    ASSERT_LT(at_, steps_.size()) << "the host wrote more than the transcript holds";
    ASSERT_TRUE(steps_[at_].out) << "step " << at_ << ": the host wrote where the controller answers";
    std::vector<std::uint8_t> want = steps_[at_].bytes;
    want.resize(64, 0);
    EXPECT_EQ(std::vector<std::uint8_t>(report.begin(), report.end()), want) << "step " << at_;
    ++at_;
  }
  std::vector<std::uint8_t> read(int) override {
    if (at_ >= steps_.size() || steps_[at_].out) return {};  // silence
    return steps_[at_++].bytes;
  }
  bool finished() const { return at_ == steps_.size(); }

 private:
  struct Step {
    bool out;
    std::vector<std::uint8_t> bytes;
  };
  std::vector<Step> steps_;
  std::size_t at_ = 0;
};

std::vector<std::vector<std::uint8_t>> three_patterns() {
  std::vector<std::uint8_t> on(16, 255), off(16, 0), gray(16, 128);
  on[3] = 0;
  return {on, off, gray};
}

}  // namespace

TEST(Dlpc350, ConfiguresAndStartsASequenceByteForByte) {
  TranscriptTransport t = TranscriptTransport::from_file("configure_and_start.txt");
  ProjectorSettings s;
  s.exposure_us = s.period_us = 16667;
  DlpProjector projector(t, s);
  projector.load(three_patterns(), 4, 4);
  EXPECT_TRUE(projector.hardware_trigger());
  projector.show(0);
  projector.show(1);  // the controller runs the sequence: nothing more is sent
  EXPECT_TRUE(t.finished());
}

TEST(Dlpc350, LongMessagesContinueInFurtherReports) {
  std::vector<std::uint8_t> payload(90);
  for (std::size_t i = 0; i < payload.size(); ++i) payload[i] = static_cast<std::uint8_t>(i + 1);
  const auto reports = dlpc350::frame_write(dlpc350::mailbox_data, 7, payload);
  ASSERT_EQ(reports.size(), 2u);
  // 92 = 0x5c bytes of command and payload: 58 of the payload fit the first report.
  EXPECT_EQ(std::vector<std::uint8_t>(reports[0].begin(), reports[0].begin() + 8), (std::vector<std::uint8_t>{0x40, 7, 0x5c, 0, 0x34, 0x1a, 1, 2}));
  EXPECT_EQ(reports[0][63], 58);
  EXPECT_EQ(reports[1][0], 59);
  EXPECT_EQ(reports[1][31], 90);
  EXPECT_EQ(reports[1][32], 0);
}

TEST(Dlpc350, MalformedAndRefusingRepliesAreErrorsThatNameTheCommand) {
  auto run = [](const std::string& transcript, auto&& what) {
    TranscriptTransport t(transcript);
    Dlpc350 dlp(t, 50);
    what(dlp);
  };
  expect_error([&] { run("> 40 00 03 00 24 1a 02\n< 00 00 00\n", [](Dlpc350& d) { d.start(); }); },
               {"PAT_START_STOP", "short reply of 3 bytes"});
  expect_error([&] { run("> 40 00 03 00 24 1a 02\n< 00 00 3f 00 01 02\n", [](Dlpc350& d) { d.start(); }); },
               {"PAT_START_STOP", "says 63 bytes", "carries 2"});
  expect_error([&] { run("> 40 00 03 00 24 1a 02\n", [](Dlpc350& d) { d.start(); }); }, {"PAT_START_STOP", "no reply within 50 ms"});
  expect_error([&] { run("> 40 00 03 00 24 1a 02\n< 00 05 00 00\n", [](Dlpc350& d) { d.start(); }); },
               {"PAT_START_STOP", "sequence 5, 0 was sent"});
  // A refusal (flags bit 5) is followed by READ_ERROR_CODE (0x0100), said in words.
  expect_error([&] { run("> 40 00 03 00 24 1a 02\n< 20 00 00 00\n> c0 00 02 00 00 01\n< 00 00 01 00 06\n", [](Dlpc350& d) { d.start(); }); },
               {"PAT_START_STOP", "refused: invalid command parameter"});
  expect_error([&] { run("> c0 00 02 00 0a 1a\n< 00 00 00 00\n", [](Dlpc350& d) { d.status(); }); }, {"STATUS_HW", "0 bytes of data, 1 expected"});
}

TEST(Dlpc350, AFailedValidationSaysWhatIsWrong) {
  std::string t = read_text(std::string(SCANPIPE_TESTS_DIR) + "/data/dlpc350/configure_and_start.txt");
  // The controller finds the exposure and the pattern numbers invalid (bits 0 and 1).
  const std::string done = "< 00 00 01 00 00\n# PAT_START_STOP: start";
  t.replace(t.find(done), 16, "< 00 00 01 00 03");
  TranscriptTransport transport(t);
  ProjectorSettings s;
  s.exposure_us = s.period_us = 16667;
  DlpProjector projector(transport, s);
  expect_error([&] { projector.load(three_patterns(), 4, 4); }, {"validation failed", "exposure or frame period invalid", "pattern numbers"});
}

TEST(Dlpc350, LookupTableWordsAndFlashLayout) {
  dlpc350::PatternEntry e;
  e.pattern_number = 5;
  e.buffer_swap = true;
  EXPECT_EQ(dlpc350::lut_word(e), 0x067114u);
  e.bit_depth = 8;
  e.pattern_number = 3;  // an 8-bit group is 0, 1 or 2
  expect_error([&] { dlpc350::lut_word(e); }, {"pattern number 3", "0..2"});
  // 26 binary patterns: 24 planes fill image 0, the rest start image 1 with a swap.
  std::vector<std::vector<std::uint8_t>> binary(26, std::vector<std::uint8_t>(4, 255));
  const auto layout = dlpc350::flash_layout(binary);
  ASSERT_EQ(layout.image_indices, (std::vector<std::uint8_t>{0, 1}));
  EXPECT_TRUE(layout.entries[24].buffer_swap);
  EXPECT_EQ(layout.entries[24].pattern_number, 0);
  EXPECT_EQ(layout.entries[23].pattern_number, 23);
}

TEST(Dlpc350, TheUsbTransportSaysNoDeviceWhereThereIsNone) {
  // This machine has no USB bus (and CI's neither): the error is clear, never a crash.
  expect_error([] { LibusbTransport t; }, {"DLPC350 (USB 0451:6401)", "no device found"});
}

TEST(Pixels, PackedFormatsUnpackToTheirValues) {
  // Mono12Packed (GigE Vision): 0xABC, 0x123 -> AB, 3C, 12 (low nibbles share the middle).
  const std::uint8_t gige12[] = {0xAB, 0x3C, 0x12};
  EXPECT_EQ(unpack_pixels("Mono12Packed", gige12, 3, 2, 1, "test"), (std::vector<std::uint16_t>{0xABC, 0x123}));
  // Mono12p (PFNC): a little-endian bit stream: 0xABC, 0x123 -> BC, 3A, 12.
  const std::uint8_t pfnc12[] = {0xBC, 0x3A, 0x12};
  EXPECT_EQ(unpack_pixels("Mono12p", pfnc12, 3, 2, 1, "test"), (std::vector<std::uint16_t>{0xABC, 0x123}));
  // Mono10Packed: 0x2AB (10 1010 1011), 0x155 -> 0xAA, low bits 11 | 01 << 4, 0x55.
  const std::uint8_t gige10[] = {0xAA, 0x13, 0x55};
  EXPECT_EQ(unpack_pixels("Mono10Packed", gige10, 3, 2, 1, "test"), (std::vector<std::uint16_t>{0x2AB, 0x155}));
  // Mono10p: four pixels in five bytes (bits 0-9, 10-19, 20-29, 30-39).
  const std::vector<std::uint16_t> four{0x3FF, 0x001, 0x200, 0x155};
  const auto bytes = pack_pixels("Mono10p", four);
  ASSERT_EQ(bytes.size(), 5u);
  EXPECT_EQ(bytes, (std::vector<std::uint8_t>{0xFF, 0x07, 0x00, 0x60, 0x55}));
  EXPECT_EQ(unpack_pixels("Mono10p", bytes.data(), bytes.size(), 4, 1, "test"), four);
  // Mono12 in 16 bits: padding bits above 12 are not image.
  const std::uint8_t wide[] = {0x34, 0xF2};
  EXPECT_EQ(unpack_pixels("Mono12", wide, 2, 1, 1, "test"), (std::vector<std::uint16_t>{0x234}));
  for (const char* f : {"Mono8", "Mono10", "Mono12", "Mono16", "Mono10Packed", "Mono12Packed", "Mono10p", "Mono12p"}) {
    SCOPED_TRACE(f);
    std::vector<std::uint16_t> px(7 * 3);
    const unsigned top = (1u << pixel_layout(f).bit_depth) - 1;
    for (std::size_t i = 0; i < px.size(); ++i) px[i] = static_cast<std::uint16_t>((i * 2654435761u) & top);
    const auto packed = pack_pixels(f, px);
    EXPECT_EQ(unpack_pixels(f, packed.data(), packed.size(), 7, 3, "test"), px);
    expect_error([&] { unpack_pixels(f, packed.data(), packed.size() - 1, 7, 3, "camera X"); }, {"camera X", "needed"});
  }
  expect_error([] { unpack_pixels("BayerRG8", nullptr, 0, 1, 1, "camera X"); }, {"camera X", "PixelFormat", "BayerRG8"});
}

TEST(RigCapture, TheCaptureSectionIsReadAndCheckedByKey) {
  const sim::Rig r = sim::parse_rig(
      "capture:\n  camera: {device: '192.168.1.20', pixel_format: Mono12Packed, exposure_us: 8000, gain: 1.5, trigger: Line0,"
      " region: [0, 8, 1280, 1000], binning: 1, packet_size: 8192, retries: 5}\n  projector: {kind: dlpc350, exposure_us: 8333, period_us: 8333}\n",
      "rig.yaml");
  EXPECT_EQ(r.capture.camera.device, "192.168.1.20");
  EXPECT_EQ(r.capture.camera.pixel_format, "Mono12Packed");
  EXPECT_EQ(*r.capture.camera.exposure_us, 8000);
  EXPECT_EQ(r.capture.camera.region->height, 1000);
  EXPECT_EQ(r.capture.camera.retries, 5);
  EXPECT_EQ(r.capture.projector.kind, "dlpc350");
  EXPECT_FALSE(sim::parse_rig("{}", "rig.yaml").capture.camera.exposure_us.has_value());
  const std::pair<const char*, std::vector<std::string>> bad[] = {
      {"capture: {camera: {device: sim, buffers: 0}}", {"capture.camera.buffers", "1 to 256"}},
      {"capture: {camera: {device: sim, retries: -1}}", {"capture.camera.retries"}},
      {"capture: {camera: {device: sim, timeout_ms: 0}}", {"capture.camera.timeout_ms", "positive"}},
      {"capture: {camera: {device: sim, region: [0, 0, 0, 10]}}", {"capture.camera.region"}},
      {"capture: {camera: {device: sim, exposure: 10}}", {"capture.camera.exposure", "unknown"}},
      {"capture: {camera: {device: cam1}, projector: {kind: beamer}}", {"capture.projector.kind", "beamer"}},
      {"capture: {camera: {device: cam1}}", {"key capture", "simulator"}},
      {"capture: {camera: {device: sim}, projector: {kind: sim, settle_ms: -1}}", {"capture.projector.settle_ms"}},
  };
  for (const auto& [text, parts] : bad) {
    SCOPED_TRACE(text);
    try {
      sim::parse_rig(text, "rig.yaml");
      ADD_FAILURE() << "accepted";
    } catch (const Error& e) {
      for (const auto& part : parts) EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << part << " not in: " << e.what();
    }
  }
}

namespace {
// A calibration file as scanpipe calibrate writes it (OpenCV FileStorage YAML).
void write_calibration_file(const std::string& path) {
  write_text(path,
             "%YAML:1.0\n---\ncamera_width: 8\ncamera_height: 6\nprojector_width: 256\nprojector_height: 160\n"
             "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 700., 0., 3.5, 0., 700., 2.5, 0., 0., 1. ]\n"
             "camera_distortion: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n"
             "projector_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 127.5, 0., 500., 79.5, 0., 0., 1. ]\n"
             "projector_distortion: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n"
             "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n"
             "T: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ -100., 0., 0. ]\n");
}

// A projector that counts what it was loaded with.
struct LoadCounter final : PatternProjector {
  bool shows;
  std::size_t loads = 0, images = 0;
  explicit LoadCounter(bool s) : shows(s) {}
  void load(const std::vector<std::vector<std::uint8_t>>& i, int, int) override { ++loads, images = i.size(); }
  void show(std::size_t) override {}
  bool shows_images() const override { return shows; }
  std::string name() const override { return "load counter"; }
};
}  // namespace

TEST(ImageFolder, NumberedImagesReplayAsViews) {
  Scratch s;
  const fs::path dir = s.dir() / "shots";
  fs::create_directories(dir);
  write_calibration_file((dir / "calib.yaml").string());
  write_text((dir / "images.yaml").string(), "calibration: calib.yaml\nturntable_deg: [0, 45]\npatterns: {phase_steps: 3}\n");
  PatternSet p;
  p.width = 256;
  p.height = 160;
  p.phase_steps = 3;
  const std::size_t n = pattern_frames(p).size();
  // Numbered out of lexical order (img_9 before img_10), alternately PNG and PGM.
  for (std::size_t i = 0; i < 2 * n; ++i) {
    std::vector<std::uint16_t> px(48, static_cast<std::uint16_t>(i));
    write_frame((dir / ("img_" + std::to_string(i) + (i % 2 ? ".pgm" : ".png"))).string(), px, 8, 6, 8);
  }
  write_text((dir / "notes.txt").string(), "not a frame");
  const Manifest m = read_manifest(dir.string());
  EXPECT_EQ(m.source, "images");
  ASSERT_EQ(m.views.size(), 2u);
  EXPECT_DOUBLE_EQ(m.views[1].turntable_deg, 45);
  ReplaySource replay(dir.string());
  NoProjector none;
  std::size_t k = 0;
  capture_views(replay, none, m.patterns, {0, 1}, {}, [&](Frame&& f) {
    EXPECT_EQ(f.pixels[0], k) << "image " << k << " out of order";
    ++k;
  });
  EXPECT_EQ(k, 2 * n);
  // The pattern images are rendered for a projector that shows them, once for the run,
  // and not for one that has nothing to show (a replay's): the frames come the same.
  for (const bool shows : {true, false}) {
    LoadCounter counter(shows);
    std::size_t frames = 0;
    capture_views(replay, counter, m.patterns, {0, 1}, {}, [&](Frame&&) { ++frames; });
    EXPECT_EQ(frames, 2 * n);
    EXPECT_EQ(counter.loads, shows ? 1u : 0u);
    EXPECT_EQ(counter.images, shows ? n : 0u);
  }
  fs::remove(dir / ("img_" + std::to_string(2 * n - 1) + ".pgm"));
  expect_error([&] { read_manifest(dir.string()); }, {"images.yaml", "not whole views"});
  write_frame((dir / "img_007.png").string(), std::vector<std::uint16_t>(48, 0), 8, 6, 8);
  expect_error([&] { read_manifest(dir.string()); }, {"img_7", "img_007", "same number"});
}

TEST(Frames, PgmFramesAreCheckedLikePngOnes) {
  Scratch s;
  std::vector<std::uint16_t> px(12);
  for (std::size_t i = 0; i < px.size(); ++i) px[i] = static_cast<std::uint16_t>(i * 5000);
  write_frame(s.path("f.pgm"), px, 4, 3, 16);
  int w = 0, h = 0;
  EXPECT_EQ(read_frame(s.path("f.pgm"), w, h), px);
  EXPECT_EQ(w, 4);
  // Both formats at both depths, an odd width: every value back in its place.
  for (const int depth : {8, 16})
    for (const std::string ext : {".pgm", ".png"}) {
      std::vector<std::uint16_t> odd(7 * 3);
      for (std::size_t i = 0; i < odd.size(); ++i) odd[i] = static_cast<std::uint16_t>(depth == 8 ? (i * 37 + 11) % 256 : (i * 3001 + 11) % 65536);
      const std::string path = s.path("odd" + std::to_string(depth) + ext);
      write_frame(path, odd, 7, 3, depth);
      EXPECT_EQ(read_frame(path, w, h), odd) << path;
      EXPECT_EQ(w, 7);
      EXPECT_EQ(h, 3);
    }
  write_text(s.path("short.pgm"), "P5\n4 3\n255\nabc");
  expect_error([&] { read_frame(s.path("short.pgm"), w, h); }, {"short.pgm", "3 bytes of samples", "12 expected"});
  write_text(s.path("odd.pgm"), "P5\n4 3\n1023\n" + std::string(24, 'x'));
  expect_error([&] { read_frame(s.path("odd.pgm"), w, h); }, {"odd.pgm", "maxval 1023"});
  write_text(s.path("p2.pgm"), "P2\n1 1\n255\n7\n");
  expect_error([&] { read_frame(s.path("p2.pgm"), w, h); }, {"p2.pgm", "no P5"});
}

TEST(BoundedQueue, HoldsTheProducerBackAndDrainsOnClose) {
  BoundedQueue<int> q(2);
  std::atomic<int> pushed{0};
  std::thread producer([&] {
    for (int i = 0; i < 5; ++i) {
      q.push(i);
      ++pushed;
    }
    q.close();
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_EQ(pushed.load(), 2) << "a full queue must hold the producer";
  std::vector<int> got;
  while (auto v = q.pop()) got.push_back(*v);
  producer.join();
  EXPECT_EQ(got, (std::vector<int>{0, 1, 2, 3, 4}));
  EXPECT_FALSE(q.push(9));
}
