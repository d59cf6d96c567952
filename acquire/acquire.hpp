#pragma once
// Frame sources: the one small interface the capture pipeline reads frames through, so
// the same code runs on the rig (a GigE Vision camera through Aravis), on a recorded
// folder, and on the simulator (whose fake camera is a real GigE Vision peer).
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/recording.hpp"

namespace scanpipe {

struct Frame {
  int width = 0, height = 0;
  std::vector<std::uint16_t> pixels;  // row-major
  std::size_t index = 0;              // pattern index within the view
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // The next frame in projection order; throws Error when none can be had.
  virtual Frame next() = 0;
};

// Frames of one view of a recording folder, in projection order.
class ReplaySource final : public FrameSource {
 public:
  ReplaySource(const std::string& recording, std::size_t view);
  Frame next() override;
  const Manifest& manifest() const { return manifest_; }

 private:
  std::string dir_;
  Manifest manifest_;
  std::size_t view_, next_ = 0;
};

// A GigE Vision camera in software-trigger mode, opened by address without discovery
// (docs/aravis.md). Each next() triggers once and waits for that frame; a frame that
// times out or arrives damaged is triggered again, up to `retries` times.
struct GigeOptions {
  std::string address = "127.0.0.1";
  std::string expected_serial;  // checked after opening when not empty
  int timeout_ms = 2000;
  int retries = 3;
  int buffers = 4;
};
class GigeSource final : public FrameSource {
 public:
  explicit GigeSource(const GigeOptions& options);
  ~GigeSource() override;
  Frame next() override;
  const std::string& serial() const { return serial_; }
  std::size_t retriggers() const { return retriggers_; }

  struct Handles;

 private:
  GigeOptions opt_;
  std::string serial_;
  std::unique_ptr<Handles> h_;
  std::size_t next_ = 0, retriggers_ = 0;
  int width_ = 0, height_ = 0;
};

}  // namespace scanpipe
