#include "acquire/window_projector.hpp"

#include <chrono>
#include <cstdlib>

#include <fmt/format.h>
#include <opencv2/highgui.hpp>

#include "core/error.hpp"

namespace scanpipe {

namespace {
const char* const window = "scanpipe projector";
}

WindowProjector::WindowProjector(const ProjectorSettings& s) : settings_(s) {
  // highgui opens its display at the first window: name it before.
  if (!s.display.empty()) setenv("DISPLAY", s.display.c_str(), 1);
  const char* display = std::getenv("DISPLAY");
  if (!display || !*display) throw Error("", name(), "no display: set capture.projector.display or DISPLAY");
}

WindowProjector::~WindowProjector() { stop(); }

void WindowProjector::load(const std::vector<std::vector<std::uint8_t>>& images, int width, int height) {
  for (std::size_t i = 0; i < images.size(); ++i)
    if (images[i].size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height))
      throw Error("", name(), fmt::format("pattern {} has {} pixels, not {} x {}", i, images[i].size(), width, height));
  images_ = images;
  width_ = width;
  height_ = height;
  if (open_) return;
  try {
    cv::namedWindow(window, cv::WINDOW_AUTOSIZE | cv::WINDOW_GUI_NORMAL);
    cv::moveWindow(window, settings_.screen_x, settings_.screen_y);
  } catch (const cv::Exception& e) {
    throw Error("", name(), fmt::format("cannot open the window on display {}: {}", std::getenv("DISPLAY"), e.msg));
  }
  open_ = true;
}

void WindowProjector::show(std::size_t pattern) {
  if (pattern >= images_.size()) throw Error("", name(), fmt::format("pattern {} was not loaded ({} are)", pattern, images_.size()));
  const cv::Mat img(height_, width_, CV_8U, images_[pattern].data());
  cv::imshow(window, img);
  // Drawing happens in the event loop: pump it through the settle delay (at least once).
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double, std::milli>(settings_.settle_ms);
  do cv::waitKey(1);
  while (std::chrono::steady_clock::now() < until);
}

void WindowProjector::stop() {
  if (!open_) return;
  cv::destroyWindow(window);
  cv::waitKey(1);
  open_ = false;
}

}  // namespace scanpipe
