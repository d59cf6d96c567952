#include "app/options.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>

#include <fmt/format.h>

namespace scanpipe::app {
namespace {

// "" when `text` is one finite number (stored in v), else what is wrong with it.
std::string parse_finite(const std::string& text, double& v) {
  if (text.empty()) return "needs a number";
  char* end = nullptr;
  errno = 0;
  v = std::strtod(text.c_str(), &end);
  if (end != text.c_str() + text.size()) return fmt::format("'{}' is not a number", text);
  if (std::isnan(v)) return "NaN is not allowed here: give a number";
  if (std::isinf(v) || errno == ERANGE) return fmt::format("'{}' is out of range", text.size() > 24 ? text.substr(0, 24) + "..." : text);
  return "";
}

CLI::Validator number_check(std::string name, std::function<std::string(double)> check) {
  return CLI::Validator(
      [check](std::string& text) {
        double v = 0;
        std::string problem = parse_finite(text, v);
        return problem.empty() ? check(v) : problem;
      },
      name);
}

std::string path_problem(const std::string& path, bool want_folder) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    switch (errno) {
      case ENOENT: return fmt::format("{}: no such {}", path, want_folder ? "folder" : "file");
      case ELOOP: return fmt::format("{}: a loop of symbolic links", path);
      case EACCES: return fmt::format("{}: permission denied", path);
      case ENOTDIR: return fmt::format("{}: a part of the path is not a folder", path);
      default: return fmt::format("{}: {}", path, std::strerror(errno));
    }
  }
  if (want_folder) return S_ISDIR(st.st_mode) ? "" : fmt::format("{}: not a folder", path);
  if (S_ISDIR(st.st_mode)) return fmt::format("{}: is a folder, not a file", path);
  if (S_ISFIFO(st.st_mode)) return fmt::format("{}: is a named pipe, not a regular file", path);
  if (!S_ISREG(st.st_mode)) return fmt::format("{}: not a regular file", path);
  if (::access(path.c_str(), R_OK) != 0) return fmt::format("{}: not readable: {}", path, std::strerror(errno));
  return "";
}

}  // namespace

CLI::Validator finite_number() {
  return number_check("NUMBER", [](double) { return std::string(); });
}

CLI::Validator positive_number() {
  return number_check("POSITIVE", [](double v) { return v > 0 ? std::string() : fmt::format("{:g} is not positive", v); });
}

CLI::Validator non_negative_number() {
  return number_check("NON-NEGATIVE", [](double v) { return v >= 0 ? std::string() : fmt::format("{:g} is negative", v); });
}

CLI::Validator number_in(double lo, double hi) {
  return number_check(fmt::format("{:g}..{:g}", lo, hi), [lo, hi](double v) {
    return v >= lo && v <= hi ? std::string() : fmt::format("{:g} is outside {:g}..{:g}", v, lo, hi);
  });
}

CLI::Validator share() {
  return CLI::Validator(
      [](std::string& text) {
        const bool percent = !text.empty() && text.back() == '%';
        double v = 0;
        const std::string problem = parse_finite(percent ? text.substr(0, text.size() - 1) : text, v);
        if (!problem.empty()) return problem;
        if (percent) v /= 100;
        if (!(v > 0 && v <= 1)) return fmt::format("{} is not a share in (0, 1] (give 0.1 or 10%)", text);
        if (percent) text = fmt::format("{:.17g}", v);
        return std::string();
      },
      "SHARE");
}

CLI::Validator normal_window() {
  return CLI::Validator(
      [](std::string& text) {
        if (text == "auto") {
          text = "-1";
          return std::string();
        }
        std::size_t used = 0;
        int r = -1;
        try {
          r = std::stoi(text, &used);
        } catch (const std::exception&) {
        }
        if (used != text.size() || r < 0 || r > 20) return fmt::format("'{}' is not auto or a radius from 0 to 20 pixels", text);
        return std::string();
      },
      "auto|0..20");
}

CLI::Validator input_file() {
  return CLI::Validator([](std::string& p) { return path_problem(p, false); }, "FILE");
}

CLI::Validator input_folder() {
  return CLI::Validator([](std::string& p) { return path_problem(p, true); }, "DIR");
}

}  // namespace scanpipe::app
