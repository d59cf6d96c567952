#pragma once
// Helpers shared by the format readers and writers (not part of the public API).
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/point_cloud.hpp"

namespace scanpipe::detail {

// A whole file, read-only, mapped from the page cache (no copy, no zero-filled buffer).
class FileBytes {
 public:
  explicit FileBytes(const std::string& path);
  ~FileBytes();
  FileBytes(const FileBytes&) = delete;
  FileBytes& operator=(const FileBytes&) = delete;
  const char* data() const { return data_; }
  std::size_t size() const { return size_; }
  std::string_view view() const { return {data_, size_}; }

 private:
  const char* data_ = nullptr;
  std::size_t size_ = 0;
  bool mapped_ = false;
};
inline FileBytes read_file_bytes(const std::string& path) { return FileBytes(path); }

// Writes through `body` into a temporary beside `path`, then renames it into place.
// On any exception the temporary is removed and the final name is left untouched.
void write_file_atomically(const std::string& path, const std::function<void(std::FILE*)>& body);

// A declared count of records checked against the bytes that can hold them, before
// anything is allocated: each record takes at least `min_bytes`.
void check_record_count(std::size_t count, std::size_t remaining, std::size_t min_bytes, const std::string& file,
                        const std::string& where, std::string_view what);

// An image side from a `scanpipe_organized W H` comment (PLY and PCD): a camera's, so
// 1..65535; anything else is refused, never clamped.
int organized_size(std::string_view token, const std::string& file, std::size_t line, std::string_view what);

// Why open(2) failed, in words ("no such file", "a loop of symbolic links").
std::string open_problem(int err);

void write_all(std::FILE* f, const void* data, std::size_t size, const std::string& path);

// Text writers build lines in `out` and hand them over a megabyte at a time.
inline void flush_text(std::FILE* f, std::string& out, const std::string& path, bool force = false) {
  if (force || out.size() > (1u << 20)) {
    write_all(f, out.data(), out.size(), path);
    out.clear();
  }
}

// Text files line by line with a 1-based line number for error messages.
class LineReader {
 public:
  LineReader(const char* begin, const char* end) : p_(begin), end_(end) {}
  // Next line without its terminator; false at the end of the data.
  bool next(std::string_view& line);
  std::size_t line_number() const { return line_; }
  const char* position() const { return p_; }

 private:
  const char* p_;
  const char* end_;
  std::size_t line_ = 0;
};

// Whitespace-separated tokens of a line, into `out` (cleared first).
void split_ws(std::string_view line, std::vector<std::string_view>& out);

inline std::string line_at(std::size_t line) { return fmt::format("line {}", line); }
// WriteOptions::comments as header lines, each after `lead` ("comment ", "# "), a line
// break inside one turned into a space.
inline std::string comment_lines(const std::vector<std::string>& comments, std::string_view lead) {
  std::string out;
  for (std::string line : comments) {
    std::replace(line.begin(), line.end(), '\n', ' ');
    std::replace(line.begin(), line.end(), '\r', ' ');
    out += std::string(lead) + line + "\n";
  }
  return out;
}
inline std::string byte_at(std::size_t offset) { return fmt::format("byte {}", offset); }

// Parses a number token; throws Error(file, line N, "...") naming `what` on failure.
double parse_double(std::string_view token, const std::string& file, std::size_t line, std::string_view what);
long long parse_integer(std::string_view token, const std::string& file, std::size_t line, std::string_view what);

// Shortest text that reads back to the same value of the storage type.
inline void append_number(std::string& out, double v, ScalarType type) {
  if (type == ScalarType::Float32)
    fmt::format_to(std::back_inserter(out), "{}", static_cast<float>(v));
  else if (type == ScalarType::Float64)
    fmt::format_to(std::back_inserter(out), "{}", v);
  else
    fmt::format_to(std::back_inserter(out), "{}", static_cast<long long>(v));
}

// Text holds decimals: a value declared float is the float nearest the text, as the
// tool that wrote it meant, not the double nearest.
inline double as_stored(double v, ScalarType type) {
  return type == ScalarType::Float32 ? static_cast<double>(static_cast<float>(v)) : v;
}

// Converts a value to `type` for writing, refusing values the type cannot hold.
double checked_for_type(double v, ScalarType type, const std::string& path, std::string_view what);

// Raw little/big endian access to binary records.
template <typename T>
inline T load_scalar(const char* p, bool swap) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  if (swap) {
    char* b = reinterpret_cast<char*>(&v);
    for (std::size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(b[i], b[sizeof(T) - 1 - i]);
  }
  return v;
}

double load_as_double(const char* p, ScalarType type, bool swap);
void store_from_double(char* p, double v, ScalarType type, bool swap);

}  // namespace scanpipe::detail
