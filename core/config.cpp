#include "core/config.hpp"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <filesystem>

#include "core/error.hpp"

namespace scanpipe {
namespace {
void flatten(const YAML::Node& node, const std::string& prefix, const std::string& path, std::vector<ConfigEntry>& out) {
  const int line = node.Mark().line + 1;
  if (node.IsMap()) {
    for (const auto& kv : node) {
      if (!kv.first.IsScalar()) throw Error(path, fmt::format("line {}", kv.first.Mark().line + 1), "keys must be plain names");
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

std::vector<ConfigEntry> load_config_entries(const std::string& path) {
  if (!std::filesystem::is_regular_file(path)) throw Error(path, "", "no such configuration file");
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::Exception& e) {
    throw Error(path, fmt::format("line {}", e.mark.line + 1), e.msg);
  }
  std::vector<ConfigEntry> out;
  if (root.IsNull()) return out;
  if (!root.IsMap()) throw Error(path, "line 1", "a configuration file must be a map of keys");
  flatten(root, "", path, out);
  return out;
}

}  // namespace scanpipe
