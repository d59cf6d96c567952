#pragma once
// YAML configuration files, loaded through one path: syntax errors name the file and
// line; the flattened entries keep the key path and line so the consumer that validates
// them (the command's option parser, a rig loader) can name the offending key.
#include <string>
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

}  // namespace scanpipe
