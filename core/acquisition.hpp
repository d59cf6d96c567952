#pragma once
// What acquisition hands on and is driven through: frames, the two small interfaces a
// capture sequence needs (a frame source, a pattern projector), and the capture settings a
// rig file gives. Plain data here; the implementations live in acquire/ (Aravis cameras,
// window and DLP projectors, recordings) and sim/ (the simulator's projector), and one
// sequencer (acquire/sequencer.hpp) drives any pair of them. See docs/acquisition.md.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace scanpipe {

// A stream's counters since it was opened (Aravis's names in brackets).
struct StreamStats {
  std::uint64_t completed = 0;        // buffers that arrived whole [n_completed_buffers]
  std::uint64_t failures = 0;         // buffers that arrived damaged [n_failures]
  std::uint64_t timeouts = 0;         // triggers with no frame within the timeout (ours)
  std::uint64_t underruns = 0;        // frames dropped for want of a buffer [n_underruns]
  std::uint64_t missing_packets = 0;  // [n_missing_packets]
  std::uint64_t resent_packets = 0;   // [n_resent_packets]
  std::uint64_t retriggers = 0;       // triggers repeated after a timeout or damage (ours)
  std::uint64_t early_frames = 0;     // frames dropped as exposed before their trigger (ours)
};

struct Frame {
  int width = 0, height = 0;
  std::vector<std::uint16_t> pixels;  // row-major, values of the source's bit depth
  std::size_t view = 0;               // the view of the run
  std::size_t pattern = 0;            // the pattern index it was triggered for (our counter)
  std::uint64_t frame_id = 0;         // the camera's id (16 bits on GigE: it wraps)
  std::uint64_t camera_timestamp_ns = 0;  // the camera's clock, 0 when it has none
  double host_time = 0;               // seconds since the source opened, when it arrived
  double trigger_latency = 0;         // seconds from the trigger to the frame's arrival
  int attempts = 1;                   // triggers it took
  StreamStats stats;                  // the source's counters when it arrived
};

// Where frames come from: a camera, a recording, an image folder. capture() returns the
// frame for `pattern` of `view`: with `trigger` it triggers the source first (software
// trigger); without, it waits for the frame a hardware trigger (the projector's output)
// starts. Throws Error naming the source, the view and the pattern when none can be had.
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual Frame capture(std::size_t view, std::size_t pattern, bool trigger) = 0;
  virtual std::string name() const = 0;
  virtual StreamStats stats() const { return {}; }
  virtual int bit_depth() const = 0;
};

// What shows the patterns. load() is given every pattern of the view before it starts;
// show(i) returns once pattern i is up and settled (or, for a projector that runs its own
// sequence and triggers the camera, once the sequence started: hardware_trigger()).
class PatternProjector {
 public:
  virtual ~PatternProjector() = default;
  virtual void load(const std::vector<std::vector<std::uint8_t>>& images, int width, int height) = 0;
  virtual void show(std::size_t pattern) = 0;
  virtual void stop() {}
  virtual bool hardware_trigger() const { return false; }
  // False for a projector with nothing to show (a replay's): the sequencer then renders no
  // images for it, and load() is not called.
  virtual bool shows_images() const { return true; }
  virtual std::string name() const = 0;
};

// A rectangle of the sensor.
struct Region {
  int x = 0, y = 0, width = 0, height = 0;
};

// Camera settings from the rig file's `capture.camera` (docs/acquisition.md). Unset
// optionals leave the camera's own value; every value set is read back after writing and
// each difference reported (AravisCamera::accepted()).
struct CameraSettings {
  std::string device = "sim";       // an Aravis id, a serial number, an IP address, or "sim"
  std::optional<Region> region;
  std::optional<int> binning;       // the same horizontally and vertically
  std::string pixel_format;         // Mono8, Mono10, Mono12, Mono10Packed, Mono12Packed, Mono10p, Mono12p, Mono16
  std::optional<double> exposure_us, gain, frame_rate;
  std::string trigger = "Software"; // or a hardware line (Line0, Line1, ...) from the projector
  std::optional<int> packet_size, packet_delay;  // GigE Vision: bytes, ticks
  int buffers = 4;
  double frame_retention_ms = 1000;  // how long a stream keeps an incomplete frame
  double timeout_ms = 1000;          // waiting for one frame
  int retries = 3;                   // re-triggers of a frame that timed out or arrived damaged
};

struct ProjectorSettings {
  std::string kind = "sim";         // sim, window or dlpc350
  std::string display;              // window: the X display (":1"); empty: $DISPLAY
  int screen_x = 0, screen_y = 0;   // window: where the projector's screen begins on the desktop
  double settle_ms = 0;             // wait after a pattern is up, before the trigger
  double exposure_us = 16667;       // dlpc350: each pattern's exposure and period
  double period_us = 16667;
};

}  // namespace scanpipe
