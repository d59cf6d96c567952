// The window projector on a real X server (Xvfb, started here): each pattern shown
// through OpenCV's highgui is read back from the screen's pixels and compared with the
// pattern image.
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <thread>

#include "acquire/sequencer.hpp"
#include "acquire/window_projector.hpp"
#include "support.hpp"

// Xlib last: it defines macros (Success, None, Status) that Eigen's headers use as names.
#include <X11/Xlib.h>
#include <X11/Xutil.h>

using namespace scanpipe;
using namespace scanpipe::test;

namespace {

class VirtualScreen {
 public:
  VirtualScreen(const std::string& display, int w, int h) {
    pid_ = spawn({display, "-screen", "0", std::to_string(w) + "x" + std::to_string(h) + "x24", "-nolisten", "tcp"}, s_.path("xvfb.log"), "Xvfb");
    wait_for([&] {
      x_ = XOpenDisplay(display.c_str());
      return x_ != nullptr;
    }, 10);
  }
  ~VirtualScreen() {
    if (x_) XCloseDisplay(x_);
    ::kill(pid_, SIGTERM);
    wait_exit(pid_);
  }
  Display* x() const { return x_; }
  // The screen's gray levels (the red channel: patterns are gray).
  std::vector<std::uint8_t> grab(int w, int h) const {
    XImage* img = XGetImage(x_, DefaultRootWindow(x_), 0, 0, static_cast<unsigned>(w), static_cast<unsigned>(h), AllPlanes, ZPixmap);
    std::vector<std::uint8_t> out(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) out[static_cast<std::size_t>(y * w + x)] = static_cast<std::uint8_t>((XGetPixel(img, x, y) >> 16) & 0xff);
    XDestroyImage(img);
    return out;
  }

 private:
  Scratch s_;
  pid_t pid_ = -1;
  Display* x_ = nullptr;
};

}  // namespace

TEST(WindowProjector, ShowsEachPatternOnTheScreen) {
  PatternSet p;
  p.width = 256;
  p.height = 160;
  p.phase_steps = 4;
  VirtualScreen screen(":77", p.width, p.height);
  ASSERT_NE(screen.x(), nullptr) << "Xvfb did not start (is the xvfb package installed? scripts/setup.sh installs it)";
  ProjectorSettings s;
  s.kind = "window";
  s.display = ":77";
  s.settle_ms = 30;
  WindowProjector projector(s);
  const auto images = projector_images(p);
  projector.load(images, p.width, p.height);
  for (std::size_t i : {std::size_t{0}, std::size_t{3}, images.size() - 1, std::size_t{1}}) {
    SCOPED_TRACE(i);
    projector.show(i);
    // Drawn once the event loop has run: the settle delay is meant to cover it; allow up to
    // two seconds on a loaded machine before calling it wrong.
    std::vector<std::uint8_t> seen;
    wait_for([&] {
      seen = screen.grab(p.width, p.height);
      return seen == images[i];
    }, 2);
    ASSERT_EQ(seen, images[i]) << "the screen does not show pattern " << i;
  }
  projector.stop();
  WindowProjector other(s);
  expect_error([&] { other.show(0); }, {"window projector", "pattern 0 was not loaded"});
}

TEST(WindowProjector, NoDisplayIsAClearError) {
  ProjectorSettings s;
  s.kind = "window";
  const char* saved = std::getenv("DISPLAY");
  unsetenv("DISPLAY");
  expect_error([&] { WindowProjector p(s); }, {"window projector", "no display"});
  if (saved) setenv("DISPLAY", saved, 1);
}
