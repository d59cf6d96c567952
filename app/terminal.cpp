#include "app/terminal.hpp"

#include <unistd.h>

#include <cstdio>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace scanpipe::app {

ProgressDisplay::ProgressDisplay(bool json, bool quiet)
    : json_(json), enabled_(!quiet), tty_(::isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()), last_(start_) {}

ProgressDisplay::~ProgressDisplay() { finish(); }

Progress ProgressDisplay::callback() {
  return [this](std::string_view step, double fraction) { update(step, fraction); };
}

void ProgressDisplay::update(std::string_view step, double fraction) {
  if (!enabled_) return;
  const std::lock_guard lock(m_);
  const auto now = std::chrono::steady_clock::now();
  const bool new_step = step != step_;
  if (new_step) step_ = std::string(step);
  if (json_) {
    // Machine-readable: every step start and at most five updates a second.
    if (!new_step && now - last_ < std::chrono::milliseconds(200) && fraction < 1.0) return;
    last_ = now;
    nlohmann::json j{{"progress", {{"step", step_}, {"fraction", fraction}}}};
    std::fprintf(stderr, "%s\n", j.dump().c_str());
    return;
  }
  // A bar only on a terminal, and only once the work has lasted a second.
  if (!tty_ || now - start_ < std::chrono::seconds(1)) return;
  if (!new_step && now - last_ < std::chrono::milliseconds(100)) return;
  last_ = now;
  const int width = 30;
  const int filled = static_cast<int>(fraction * width + 0.5);
  std::fprintf(stderr, "\r%-16.16s [%s%s] %3d%%", step_.c_str(), std::string(static_cast<std::size_t>(filled), '#').c_str(),
               std::string(static_cast<std::size_t>(width - filled), ' ').c_str(), static_cast<int>(fraction * 100 + 0.5));
  std::fflush(stderr);
  drawn_ = true;
}

void ProgressDisplay::finish() {
  const std::lock_guard lock(m_);
  if (drawn_) {
    std::fprintf(stderr, "\r%60s\r", "");
    std::fflush(stderr);
    drawn_ = false;
  }
}

}  // namespace scanpipe::app
