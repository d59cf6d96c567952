#pragma once
// Typed reads from a YAML map that name the file, the key and its line on every problem:
// the rig file's and the image folder's readers share them.
#include <yaml-cpp/yaml.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <string>
#include <type_traits>

#include <fmt/format.h>

#include "core/config.hpp"
#include "core/error.hpp"
#include "core/patterns.hpp"

namespace scanpipe {

template <typename T>
inline bool all_finite(const T& v) {
  if constexpr (std::is_floating_point_v<T>) return std::isfinite(v);
  else if constexpr (requires { v.begin(); } && !std::is_same_v<T, std::string>) {
    for (const auto& x : v)
      if (!all_finite(x)) return false;
    return true;
  } else return true;
}

struct YamlReader {
  std::string file;
  template <typename T>
  void get(const YAML::Node& node, const std::string& key, const std::string& path, T& out) const {
    const YAML::Node v = node[key];
    if (!v) return;  // keep the default
    try {
      out = v.as<T>();
    } catch (const YAML::Exception&) {
      throw Error(file, fmt::format("line {}", v.Mark().line + 1), fmt::format("key {}: '{}' is not a valid value", path + key, YAML::Dump(v)));
    }
    if (!all_finite(out))
      throw Error(file, fmt::format("line {}", v.Mark().line + 1), fmt::format("key {}: '{}' is not a finite number", path + key, YAML::Dump(v)));
  }
  void vec3(const YAML::Node& node, const std::string& key, const std::string& path, Eigen::Vector3d& out) const {
    const YAML::Node v = node[key];
    if (!v) return;
    if (!v.IsSequence() || v.size() != 3)
      throw Error(file, fmt::format("line {}", v.Mark().line + 1), fmt::format("key {}: needs [x, y, z]", path + key));
    std::vector<double> xyz;
    get(node, key, path, xyz);
    out = {xyz[0], xyz[1], xyz[2]};
  }
  void check_keys(const YAML::Node& node, const std::string& path, std::initializer_list<const char*> known) const {
    if (!node) return;
    if (!node.IsMap()) throw Error(file, fmt::format("line {}", node.Mark().line + 1), fmt::format("key {}: must be a map", path.empty() ? "(top)" : path.substr(0, path.size() - 1)));
    check_unique_keys(node, path.empty() ? "" : path.substr(0, path.size() - 1), file);
    for (const auto& kv : node) {
      const std::string k = kv.first.Scalar();
      if (std::find_if(known.begin(), known.end(), [&](const char* n) { return k == n; }) == known.end())
        throw Error(file, fmt::format("line {}", kv.first.Mark().line + 1), fmt::format("key {}{}: unknown", path, k));
    }
  }
  void positive(double v, const std::string& key) const {
    if (!(v > 0)) throw Error(file, "key " + key, fmt::format("must be positive, got {}", v));
  }
};


// A pattern set's keys (gray_columns, gray_rows, inverse, phase_steps, phase_period,
// phase_rows, heterodyne_periods) under `node`, when present; the size stays the caller's.
inline void read_pattern_set(const YamlReader& r, const YAML::Node& p, const std::string& prefix, PatternSet& s) {
  if (!p) return;
  r.check_keys(p, prefix, {"gray_columns", "gray_rows", "inverse", "phase_steps", "phase_period", "phase_rows", "heterodyne_periods"});
  r.get(p, "gray_columns", prefix, s.gray_columns);
  r.get(p, "gray_rows", prefix, s.gray_rows);
  r.get(p, "inverse", prefix, s.inverse);
  r.get(p, "phase_steps", prefix, s.phase_steps);
  r.get(p, "phase_period", prefix, s.phase_period);
  r.get(p, "phase_rows", prefix, s.phase_rows);
  r.get(p, "heterodyne_periods", prefix, s.heterodyne_periods);
}

}  // namespace scanpipe
