#pragma once
// Wall time for the reports' per-stage timings: a steady clock (never set back), read in
// seconds. One helper for every stage, so that all time the same way.
#include <chrono>

namespace scanpipe {

using SteadyClock = std::chrono::steady_clock;

// Seconds from `start` to now.
inline double seconds_since(SteadyClock::time_point start) { return std::chrono::duration<double>(SteadyClock::now() - start).count(); }

}  // namespace scanpipe
