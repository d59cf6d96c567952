#include "core/outputs.hpp"

#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <list>
#include <mutex>
#include <thread>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/io.hpp"

namespace scanpipe {
namespace fs = std::filesystem;
namespace {

// What an interrupt must remove. Commit holds the lock while it renames, so the watcher
// sees each output either still staged (removed) or in place (kept), never half moved.
struct Registry {
  std::mutex mutex;
  std::list<std::pair<std::string, bool>> paths;  // path, is_folder
  // staged -> final, for messages. Kept after the set is gone: an error is printed after
  // the failed run's OutputSet has been unwound (a few strings per output, per process).
  std::list<std::pair<std::string, std::string>> names;
};
Registry& registry() {
  static Registry r;
  return r;
}

void remove_path(const std::string& path, bool is_folder) {
  std::error_code ec;
  if (is_folder)
    fs::remove_all(path, ec);
  else
    fs::remove(path, ec);
}

std::string staged_name(const fs::path& final_path) {
  static std::atomic<unsigned> counter{0};
  const fs::path parent = final_path.parent_path();
  return (parent / fmt::format(".scanpipe-{}-{}-{}", static_cast<long>(::getpid()), counter++, final_path.filename().string()))
      .string();
}

fs::path folder_of(const std::string& path) {
  const fs::path p = fs::path(path).parent_path();
  return p.empty() ? fs::path(".") : p;
}

void check_parent(const std::string& path) {
  const fs::path dir = folder_of(path);
  std::error_code ec;
  const auto st = fs::status(dir, ec);
  if (!fs::exists(st)) throw Error(path, "", fmt::format("the folder {} does not exist", dir.string()));
  if (!fs::is_directory(st)) throw Error(path, "", fmt::format("{} is not a folder", dir.string()));
  if (::access(dir.c_str(), W_OK | X_OK) != 0)
    throw Error(path, "", fmt::format("the folder {} is not writable: {}", dir.string(), std::strerror(errno)));
  // As root access() says yes to anything; a read-only mount still refuses: ask it.
  const std::string probe = staged_name(fs::path(path));
  const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) throw Error(path, "", fmt::format("cannot create files in {}: {}", dir.string(), std::strerror(errno)));
  ::close(fd);
  ::unlink(probe.c_str());
}

void check_not_input(const std::string& path, std::span<const std::string> inputs) {
  std::error_code ec;
  for (const auto& in : inputs)
    if (fs::exists(path, ec) && fs::equivalent(path, in, ec))
      throw Error(path, "", fmt::format("is also an input of this run ({}); write the result elsewhere", in));
}

// rename(2) that either replaces nothing (final absent) or swaps with what is there, so
// the old content stays reachable under `staged` until the whole set is in place.
bool put_in_place(const std::string& staged, const std::string& final_path, bool& swapped) {
  swapped = fs::exists(fs::symlink_status(final_path));
  if (swapped) return ::renameat2(AT_FDCWD, staged.c_str(), AT_FDCWD, final_path.c_str(), RENAME_EXCHANGE) == 0;
  return ::renameat2(AT_FDCWD, staged.c_str(), AT_FDCWD, final_path.c_str(), RENAME_NOREPLACE) == 0;
}

}  // namespace

std::string final_name_of(const std::string& path) {
  std::lock_guard lock(registry().mutex);
  for (const auto& [staged, final_path] : registry().names) {
    if (path == staged) return final_path;
    if (path.size() > staged.size() && path.compare(0, staged.size(), staged) == 0 && path[staged.size()] == '/')
      return final_path + path.substr(staged.size());
  }
  return path;
}

void check_output_file(const std::string& path, std::span<const std::string> inputs) {
  if (path.empty()) throw Error("", "output", "an empty path");
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw Error(path, "", "is a folder; an output file needs a file name");
  check_parent(path);
  check_not_input(path, inputs);
}

Temporary::Temporary(std::string path, bool is_folder) : path_(std::move(path)), is_folder_(is_folder) {
  std::lock_guard lock(registry().mutex);
  registry().paths.emplace_back(path_, is_folder_);
}

Temporary::~Temporary() {
  std::lock_guard lock(registry().mutex);
  auto& paths = registry().paths;
  const auto it = std::find(paths.begin(), paths.end(), std::pair{path_, is_folder_});
  if (it != paths.end()) paths.erase(it);
  if (!released_) remove_path(path_, is_folder_);
}

void Temporary::release() {
  std::lock_guard lock(registry().mutex);
  auto& paths = registry().paths;
  const auto it = std::find(paths.begin(), paths.end(), std::pair{path_, is_folder_});
  if (it != paths.end()) paths.erase(it);
  released_ = true;
}

OutputSet::OutputSet(std::vector<std::string> inputs) : inputs_(std::move(inputs)) {}

OutputSet::~OutputSet() {
  if (committed_) return;
  std::lock_guard lock(registry().mutex);
  auto& paths = registry().paths;
  for (const auto& e : entries_) {
    paths.remove(std::pair{e.staged, e.is_folder});
    remove_path(e.staged, e.is_folder);
  }
}

std::string OutputSet::file(const std::string& final_path) {
  for (const auto& e : entries_)
    if (fs::path(e.final_path).lexically_normal() == fs::path(final_path).lexically_normal())
      throw Error(final_path, "", "named twice as an output of this run");
  check_output_file(final_path, inputs_);
  Entry e{final_path, staged_name(fs::path(final_path)), false};
  std::lock_guard lock(registry().mutex);
  registry().paths.emplace_back(e.staged, false);
  registry().names.emplace_back(e.staged, final_path);
  entries_.push_back(std::move(e));
  return entries_.back().staged;
}

std::string OutputSet::typed_file(const std::string& final_path) {
  format_from_path(final_path);
  return file(final_path);
}

std::string OutputSet::folder(const std::string& final_path) {
  if (final_path.empty()) throw Error("", "output", "an empty folder name");
  const fs::path p = fs::path(final_path).lexically_normal();
  const std::string clean = p.filename().empty() ? p.parent_path().string() : p.string();
  std::error_code ec;
  const auto st = fs::symlink_status(clean, ec);
  if (fs::exists(st)) {
    if (!fs::is_directory(st)) throw Error(clean, "", "exists and is not a folder");
    if (!fs::is_empty(clean, ec) && !fs::exists(fs::path(clean) / "manifest.json"))
      throw Error(clean, "", "exists and is not a recording (no manifest.json): refusing to replace it; name a new folder");
  }
  check_parent(clean);
  check_not_input(clean, inputs_);
  Entry e{clean, staged_name(fs::path(clean)), true};
  {
    std::lock_guard lock(registry().mutex);
    registry().paths.emplace_back(e.staged, true);
    registry().names.emplace_back(e.staged, clean);
  }
  if (!fs::create_directory(e.staged, ec)) throw Error(clean, "", fmt::format("cannot create a folder beside it: {}", ec.message()));
  entries_.push_back(std::move(e));
  return entries_.back().staged;
}

void OutputSet::commit() {
  std::lock_guard lock(registry().mutex);
  auto& paths = registry().paths;
  std::vector<std::pair<const Entry*, bool>> placed;  // entry, swapped with an old one
  for (const auto& e : entries_) {
    bool swapped = false;
    if (!fs::exists(fs::symlink_status(e.staged))) {
      // A registered output the run never wrote is a bug of the caller, not of the user.
      throw Error(e.final_path, "", "was not written by the run");
    }
    if (!put_in_place(e.staged, e.final_path, swapped)) {
      const std::string why = std::strerror(errno);
      for (auto it = placed.rbegin(); it != placed.rend(); ++it) {  // put back what was there
        if (it->second)
          ::renameat2(AT_FDCWD, it->first->staged.c_str(), AT_FDCWD, it->first->final_path.c_str(), RENAME_EXCHANGE);
        else
          ::rename(it->first->final_path.c_str(), it->first->staged.c_str());
      }
      throw Error(e.final_path, "", fmt::format("cannot move the finished output into place: {}", why));
    }
    placed.emplace_back(&e, swapped);
  }
  // Everything is in place; what the staged names hold now is the replaced old content.
  for (const auto& e : entries_) {
    paths.remove(std::pair{e.staged, e.is_folder});
    remove_path(e.staged, e.is_folder);
  }
  committed_ = true;
}

void install_interrupt_cleanup() {
  static std::once_flag once;
  std::call_once(once, [] {
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGINT);
    sigaddset(&set, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &set, nullptr);  // inherited by every thread started later
    std::thread([set] {
      int sig = 0;
      if (sigwait(&set, &sig) != 0) return;
      std::lock_guard lock(registry().mutex);
      for (const auto& [path, is_folder] : registry().paths) remove_path(path, is_folder);
      const char* name = sig == SIGINT ? "SIGINT" : "SIGTERM";
      const std::string msg = fmt::format("\nscanpipe: interrupted ({}): stopped; unfinished outputs removed, nothing written under a final name\n", name);
      if (::write(STDERR_FILENO, msg.data(), msg.size()) < 0) {
      }
      ::_exit(128 + sig);
    }).detach();
  });
}

}  // namespace scanpipe
