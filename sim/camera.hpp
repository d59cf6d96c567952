#pragma once
// The simulated rig on the wire: an Aravis GigE Vision fake camera (real GVCP/GVSP over
// loopback) whose frames are the rig's rendered pattern frames. In software-trigger mode
// each trigger yields the frame of the pattern the simulator's projector shows
// (SimProjector, which the sequencer drives like any projector); with no projector
// attached each trigger yields the next frame in projection order, so a script can serve
// views too (`scanpipe sim camera` reads "view N" and "pattern I" lines on stdin).
// select_view() renders and switches the view. Any GigE Vision client can capture from it.
//
// See docs/aravis.md: one fake per address (127.0.0.x), frame ids are
// 16-bit and wrap (the server counts patterns itself), triggers are polled (200 Hz here).
#include <memory>
#include <string>

#include "core/acquisition.hpp"
#include "sim/render.hpp"

namespace scanpipe::sim {

class FakeCameraServer {
 public:
  // Starts serving on `address` (e.g. "127.0.0.1") with view 0 selected. Throws Error
  // when the fake camera cannot start.
  FakeCameraServer(const Renderer& renderer, const std::string& address, const std::string& serial = "SCANPIPE-SIM");
  ~FakeCameraServer();
  FakeCameraServer(const FakeCameraServer&) = delete;
  FakeCameraServer& operator=(const FakeCameraServer&) = delete;

  void select_view(std::size_t view);        // renders the view's frames; the next trigger starts it
  // The projector's side: from now on every trigger yields pattern `pattern`'s frame
  // (until the next call) instead of advancing through the view.
  void show_pattern(std::size_t pattern);
  std::size_t view() const;
  std::size_t frames_per_view() const;
  std::size_t frames_served() const;         // since start
  // A copy of frame `index` of the current view: select_view() may replace the view's
  // frames at any time (from another thread too), so no reference into them is handed out.
  std::vector<std::uint16_t> frame(std::size_t index) const;
  const std::string& serial() const { return serial_; }

  struct State;

 private:
  std::string serial_;
  std::unique_ptr<State> state_;
};

// The simulator's projector: tells the fake camera which pattern is up. With it the
// turntable is the server's select_view (the Positioner of a sequencer run).
class SimProjector final : public PatternProjector {
 public:
  explicit SimProjector(FakeCameraServer& server) : server_(server) {}
  // The simulator renders its own frames; the images only have to be the rig's count.
  void load(const std::vector<std::vector<std::uint8_t>>& images, int width, int height) override;
  void show(std::size_t pattern) override { server_.show_pattern(pattern); }
  std::string name() const override { return "simulated projector"; }

 private:
  FakeCameraServer& server_;
};

}  // namespace scanpipe::sim
