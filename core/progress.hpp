#pragma once
// The one progress callback type every long step reports through (docs/architecture.md).
// The command turns it into a terminal bar or JSON lines; libraries only call it.
#include <functional>
#include <string_view>

namespace scanpipe {

// step: a short name ("normals", "initialization"); fraction in [0, 1].
using Progress = std::function<void(std::string_view step, double fraction)>;

inline void report(const Progress& progress, std::string_view step, double fraction) {
  if (progress) progress(step, fraction);
}

}  // namespace scanpipe
