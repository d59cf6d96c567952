#include "core/error.hpp"

namespace scanpipe {
namespace {
std::string compose(const std::string& file, const std::string& where, const std::string& problem) {
  std::string s;
  if (!file.empty()) s += file + ": ";
  if (!where.empty()) s += where + ": ";
  return s + problem;
}
}  // namespace

Error::Error(std::string file, std::string where, std::string problem)
    : std::runtime_error(compose(file, where, problem)),
      file_(std::move(file)),
      where_(std::move(where)),
      problem_(std::move(problem)) {}

}  // namespace scanpipe
