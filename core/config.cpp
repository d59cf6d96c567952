#include "core/config.hpp"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <filesystem>

#include "core/error.hpp"
#include "core/io_detail.hpp"

namespace scanpipe {
namespace {
YAML::Node load_yaml(std::string_view text, const std::string& path) {
  try {
    return YAML::Load(std::string(text));
  } catch (const YAML::Exception& e) {
    throw Error(path, fmt::format("line {}", e.mark.line + 1), e.msg);
  }
}

void flatten(const YAML::Node& node, const std::string& prefix, const std::string& path, std::vector<ConfigEntry>& out) {
  const int line = node.Mark().line + 1;
  if (node.IsMap()) {
    check_unique_keys(node, prefix, path);
    for (const auto& kv : node) {
      const std::string key = prefix.empty() ? kv.first.Scalar() : prefix + "." + kv.first.Scalar();
      flatten(kv.second, key, path, out);
    }
  } else if (node.IsSequence()) {
    ConfigEntry e{prefix, {}, line};
    for (const auto& item : node) {
      if (!item.IsScalar()) throw Error(path, fmt::format("line {}", item.Mark().line + 1), fmt::format("key {}: lists may hold plain values only", prefix));
      e.values.push_back(item.Scalar());
    }
    out.push_back(std::move(e));
  } else if (node.IsScalar()) {
    out.push_back(ConfigEntry{prefix, {node.Scalar()}, line});
  } else if (node.IsNull()) {
    throw Error(path, fmt::format("line {}", line), fmt::format("key {} has no value", prefix));
  }
}
}  // namespace

void check_unique_keys(const YAML::Node& map, const std::string& prefix, const std::string& path) {
  std::vector<std::pair<std::string, int>> seen;
  for (const auto& kv : map) {
    const int line = kv.first.Mark().line + 1;
    if (!kv.first.IsScalar()) throw Error(path, fmt::format("line {}", line), "keys must be plain names");
    const std::string& k = kv.first.Scalar();
    for (const auto& [name, first] : seen)
      if (name == k)
        throw Error(path, fmt::format("line {}", line),
                    fmt::format("key {}{} given twice (first on line {}): which value is meant?", prefix.empty() ? "" : prefix + ".", k, first));
    seen.emplace_back(k, line);
  }
}

YAML::Node load_yaml_file(const std::string& path) {
  const detail::FileBytes bytes(path);
  return load_yaml(bytes.view(), path);
}

std::vector<ConfigEntry> load_config_entries(const std::string& path) {
  const detail::FileBytes bytes(path);
  return parse_config_entries(bytes.view(), path);
}

std::vector<ConfigEntry> parse_config_entries(std::string_view text, const std::string& path) {
  const YAML::Node root = load_yaml(text, path);
  std::vector<ConfigEntry> out;
  if (root.IsNull()) return out;
  if (!root.IsMap()) throw Error(path, "line 1", "a configuration file must be a map of keys");
  flatten(root, "", path, out);
  return out;
}

}  // namespace scanpipe
