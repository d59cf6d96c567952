#pragma once
// What the command shows while it works: a progress bar on a terminal (for steps that
// last over a second), or JSON lines with --json, both on stderr; stdout keeps the result.
#include <chrono>
#include <mutex>
#include <string>

#include "core/progress.hpp"

namespace scanpipe::app {

class ProgressDisplay {
 public:
  ProgressDisplay(bool json, bool quiet);
  ~ProgressDisplay();
  ProgressDisplay(const ProgressDisplay&) = delete;
  ProgressDisplay& operator=(const ProgressDisplay&) = delete;

  // A callback for the libraries; safe to call from any thread (a pipeline's stages report
  // from their own).
  Progress callback();
  void finish();  // clears the bar line, if one was drawn

 private:
  void update(std::string_view step, double fraction);
  bool json_, enabled_, tty_;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point start_, last_;
  std::string step_;
  std::mutex m_;
};

}  // namespace scanpipe::app
