#pragma once
// Shared by the benchmarks: median wall time of repeated runs, and the data folder.
// Absolute times on a shared machine are noise; every benchmark prints ratios against a
// baseline measured in the same run.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

namespace scanpipe::bench {

template <typename F>
double median_seconds(int repeats, F&& f) {
  std::vector<double> t;
  for (int i = 0; i < repeats; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

inline std::string data_file(const std::string& relative) { return std::string(SCANPIPE_DATA_DIR) + "/" + relative; }

}  // namespace scanpipe::bench
