#pragma once
#include <sys/types.h>

#include <functional>
// Shared helpers for the suites: the extracted CGAL data, scratch folders, running the
// command.
#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <string>

#include "core/io.hpp"
#include "core/point_cloud.hpp"

namespace scanpipe::test {

// A file of CGAL's demo data set as extracted by scripts/setup.sh; fails the test (not
// skips it) when missing, since the README's set-up must have run.
std::string data_file(const std::string& relative);

// A fresh empty folder for one test, removed at exit.
class Scratch {
 public:
  Scratch();
  ~Scratch();
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
};

void write_text(const std::string& path, const std::string& text);

// Every entry below `dir` (hidden ones too) with a regular file's content: what a failed
// run must leave exactly as it was. Empty when `dir` does not exist.
std::map<std::string, std::string> snapshot(const std::filesystem::path& dir);
std::string read_text(const std::string& path);

// Runs `scanpipe ARGS`; returns the exit code and captures stdout and stderr.
struct RunResult {
  int exit_code = -1;
  std::string out, err;
};
RunResult run_scanpipe(const std::string& args);

// Starts `program ARGS` (scanpipe's when `program` is empty) with stderr into `err`,
// stdout to /dev/null; waits for a child's exit (128 + N... as a shell reports it: 1000 +
// N when a signal N ended it); waits until `ready` holds, at most `seconds`.
pid_t spawn(const std::vector<std::string>& args, const std::string& err, const std::string& program = "");
int wait_exit(pid_t pid);
bool wait_for(const std::function<bool()>& ready, double seconds);

// The loopback alias 127.0.0.N, added to `lo` when missing (root, as CI runs), so that a
// fake camera serves on an address of its own; 127.0.0.1 when that fails.
std::string loopback_alias(int n);

// Expects `f` to throw scanpipe::Error whose message contains every one of `parts`.
template <typename F>
void expect_error(F&& f, std::initializer_list<std::string> parts);

// A cloud with every kind of attribute, for round trips.
PointCloud full_cloud(std::size_t n);

// Exact equality of every attribute (values, not storage types).
void expect_same_cloud(const PointCloud& a, const PointCloud& b);

// Write options of one encoding, no header comments.
inline WriteOptions encoding(bool binary, bool big_endian) {
  WriteOptions o;
  o.binary = binary;
  o.big_endian = big_endian;
  return o;
}

}  // namespace scanpipe::test

#include "core/error.hpp"

template <typename F>
void scanpipe::test::expect_error(F&& f, std::initializer_list<std::string> parts) {
  try {
    f();
    ADD_FAILURE() << "expected scanpipe::Error";
  } catch (const scanpipe::Error& e) {
    const std::string msg = e.what();
    for (const auto& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
  }
}
