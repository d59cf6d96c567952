#pragma once
// The outputs of one run, committed together or not at all (docs/robustness.md).
//
// Every output (a cloud, a report, a picture, a recording folder) is first written under
// a hidden name beside its final one; commit() renames all of them into place at the end.
// A run that fails, or is interrupted by SIGINT or SIGTERM, leaves nothing under a final
// name, and a file or recording that already had that name survives untouched. Paths are
// checked when they are registered, before the work starts, so a run never computes for
// minutes and then finds its report folder missing.
//
// Signals are process-wide, so the temporaries are too: one registry per process holds
// what an interrupt must remove or put back. It is the only process-wide state here.
#include <span>
#include <string>
#include <vector>

namespace scanpipe {

// Throws Error naming `path` when it cannot be an output file: its folder is missing or
// not writable, it is a folder, or it is one of `inputs`.
void check_output_file(const std::string& path, std::span<const std::string> inputs = {});

class OutputSet {
 public:
  // `inputs`: files and folders the run reads, which no output may overwrite.
  explicit OutputSet(std::vector<std::string> inputs = {});
  ~OutputSet();  // removes what was staged and not committed
  OutputSet(const OutputSet&) = delete;
  OutputSet& operator=(const OutputSet&) = delete;

  // Registers an output file; returns the path to write it at (same folder, same
  // extension, so format detection by extension still works).
  std::string file(const std::string& final_path);
  // The same for a file whose format its extension names (a cloud or a mesh): an unknown
  // extension throws Error here, before the work that would fill the file.
  std::string typed_file(const std::string& final_path);
  // Registers an output folder (a recording): created empty at the returned path. An
  // existing folder of that name is replaced on commit only if it is empty or holds a
  // manifest.json (a recording); anything else is refused here.
  std::string folder(const std::string& final_path);

  // Puts every output in place. On failure puts back what was there and throws Error.
  void commit();

 private:
  struct Entry {
    std::string final_path, staged;
    bool is_folder = false;
  };
  std::vector<std::string> inputs_;
  std::vector<Entry> entries_;
  bool committed_ = false;
};

// The name a user knows for `path`: a staged output (or a file inside a staged folder)
// maps to its final name, anything else to itself. Error messages use it.
std::string final_name_of(const std::string& path);

// A temporary to remove if the run is interrupted or fails (RAII). Used by
// write_file_atomically and by OutputSet.
class Temporary {
 public:
  Temporary(std::string path, bool is_folder);
  ~Temporary();  // removes the path unless released
  Temporary(const Temporary&) = delete;
  Temporary& operator=(const Temporary&) = delete;
  void release();  // it became a final file: keep it
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  bool is_folder_;
  bool released_ = false;
};

// Called once by the command before any other thread starts: SIGINT and SIGTERM are
// blocked in every thread and handled by a watcher thread that removes every registered
// temporary, says so on stderr and exits with 128 + the signal number.
void install_interrupt_cleanup();

}  // namespace scanpipe
