#pragma once
// YAML configuration files, loaded through one path: syntax errors name the file and
// line; the flattened entries keep the key path and line so the consumer that validates
// them (the command's option parser, a rig loader) can name the offending key.
#include <string>
#include <string_view>
#include <yaml-cpp/node/node.h>
#include <vector>

namespace scanpipe {

struct ConfigEntry {
  std::string key;                  // dotted path: "simplify.interval"
  std::vector<std::string> values;  // one for a scalar, several for a list of scalars
  int line = 0;                     // 1-based line in the file
};

// Nested maps become dotted keys; lists of scalars become multi-valued entries.
// Throws Error(path, "line N", ...) for unreadable files, bad YAML or unsupported shapes.
std::vector<ConfigEntry> load_config_entries(const std::string& path);
std::vector<ConfigEntry> parse_config_entries(std::string_view text, const std::string& path);  // from memory

// For other YAML readers (rig files): the file parsed, syntax errors as Error(path, line);
// and a map's keys checked for duplicates (yaml-cpp keeps both silently).
YAML::Node load_yaml_file(const std::string& path);
void check_unique_keys(const YAML::Node& map, const std::string& prefix, const std::string& path);

}  // namespace scanpipe
