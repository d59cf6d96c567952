#pragma once
// A projector that is a screen: the patterns shown in a borderless window that covers
// the projector's screen (OpenCV's highgui), each held for the settle delay before the
// camera is triggered (a projector's input lag and the LCD's response). The window sits
// at the projector screen's origin on the desktop (screen_x, screen_y) with the pattern's
// own size, so it covers that screen with or without a window manager.
#include <string>

#include "core/acquisition.hpp"

namespace scanpipe {

class WindowProjector final : public PatternProjector {
 public:
  explicit WindowProjector(const ProjectorSettings& settings);
  ~WindowProjector() override;
  WindowProjector(const WindowProjector&) = delete;
  WindowProjector& operator=(const WindowProjector&) = delete;

  void load(const std::vector<std::vector<std::uint8_t>>& images, int width, int height) override;
  void show(std::size_t pattern) override;
  void stop() override;
  std::string name() const override { return "window projector"; }

 private:
  ProjectorSettings settings_;
  std::vector<std::vector<std::uint8_t>> images_;
  int width_ = 0, height_ = 0;
  bool open_ = false;
};

}  // namespace scanpipe
