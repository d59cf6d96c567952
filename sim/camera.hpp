#pragma once
// The simulated rig on the wire: an Aravis GigE Vision fake camera (real GVCP/GVSP over
// loopback) whose frames are the rig's rendered pattern frames. In software-trigger mode
// each trigger yields the next pattern frame of the current view, in projection order;
// select_view() (the side channel; `scanpipe sim camera` reads "view N" lines on stdin)
// renders and switches the view. Any GigE Vision client can capture from it.
//
// See docs/aravis.md: one fake per address (127.0.0.x), frame ids are
// 16-bit and wrap (the server counts patterns itself), triggers are polled (200 Hz here).
#include <memory>
#include <string>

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

}  // namespace scanpipe::sim
