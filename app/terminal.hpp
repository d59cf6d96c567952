#pragma once
// What the command shows while it works: a progress bar on a terminal (for steps that
// last over a second), or JSON lines with --json, both on stderr; stdout keeps the result.
#include <chrono>
#include <string>

#include "core/progress.hpp"

namespace scanpipe::app {

class ProgressDisplay {
 public:
  ProgressDisplay(bool json, bool quiet);
  ~ProgressDisplay();
  ProgressDisplay(const ProgressDisplay&) = delete;
  ProgressDisplay& operator=(const ProgressDisplay&) = delete;

  // A callback for the libraries; safe to call from the thread that owns it.
  Progress callback();
  void finish();  // clears the bar line, if one was drawn

 private:
  void update(std::string_view step, double fraction);
  bool json_, enabled_, tty_;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point start_, last_;
  std::string step_;
};

}  // namespace scanpipe::app
