#include "core/io_detail.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <limits>

#include "core/outputs.hpp"

namespace scanpipe::detail {

std::string open_problem(int err) {
  switch (err) {
    case ENOENT: return "no such file";
    case ELOOP: return "a loop of symbolic links";
    case EACCES: return "permission denied";
    case ENOTDIR: return "a part of the path is not a folder";
    case ENAMETOOLONG: return "the path is too long";
    default: return std::strerror(err);
  }
}

std::string not_regular_problem(mode_t mode) {
  if (S_ISDIR(mode)) return "is a folder, not a file";
  if (S_ISFIFO(mode)) return "is a named pipe, not a regular file (copy it to a file first)";
  if (S_ISSOCK(mode)) return "is a socket, not a regular file";
  if (S_ISCHR(mode) || S_ISBLK(mode)) return "is a device, not a regular file";
  return "not a regular file";
}

FileBytes::FileBytes(const std::string& path) {
  // O_NONBLOCK: opening a named pipe must not wait for a writer; the type check follows.
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK | O_NOCTTY);
  if (fd < 0) throw Error(path, "", fmt::format("cannot open for reading: {}", open_problem(errno)));
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    const mode_t mode = st.st_mode;
    ::close(fd);
    throw Error(path, "", not_regular_problem(mode));
  }
  size_ = static_cast<std::size_t>(st.st_size);
  if (size_ > 0) {
    void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
    if (p == MAP_FAILED) {
      ::close(fd);
      throw Error(path, "", fmt::format("cannot map for reading: {}", std::strerror(errno)));
    }
    data_ = static_cast<const char*>(p);
    mapped_ = true;
  }
  ::close(fd);
}

FileBytes::~FileBytes() {
  if (mapped_) ::munmap(const_cast<char*>(data_), size_);
}

void write_all(std::FILE* f, const void* data, std::size_t size, const std::string& path) {
  if (size && std::fwrite(data, 1, size, f) != size)
    throw Error(path, "", fmt::format("write failed: {}", std::strerror(errno)));
}

void write_file_atomically(const std::string& path, const std::function<void(std::FILE*)>& body) {
  namespace fs = std::filesystem;
  const fs::path target(path);
  // Same folder, so the rename is atomic; the pid keeps parallel writers apart. The
  // temporary is registered, so an interrupt removes it too.
  Temporary tmp((target.parent_path() / fmt::format(".{}.tmp-{}", target.filename().string(), static_cast<long>(::getpid()))).string(),
                false);
  std::FILE* f = std::fopen(tmp.path().c_str(), "wb");
  if (!f) throw Error(path, "", fmt::format("cannot open for writing: {}", open_problem(errno)));
  try {
    body(f);
    if (std::fflush(f) != 0) throw Error(path, "", fmt::format("write failed: {}", std::strerror(errno)));
  } catch (...) {
    std::fclose(f);
    throw;
  }
  if (std::fclose(f) != 0) throw Error(path, "", fmt::format("write failed: {}", std::strerror(errno)));
  if (::rename(tmp.path().c_str(), path.c_str()) != 0)
    throw Error(path, "", fmt::format("cannot rename the finished temporary file into place: {}", std::strerror(errno)));
  tmp.release();
}

void check_record_count(std::size_t count, std::size_t remaining, std::size_t min_bytes, const std::string& file,
                        const std::string& where, std::string_view what) {
  // A few thousand records of slack let a merely short file reach the reader's precise
  // "file ends after N of M" message; beyond that the count is refused unallocated.
  constexpr std::size_t slack = 4096;
  if (min_bytes == 0) min_bytes = 1;
  if (count > remaining / min_bytes + slack)
    throw Error(file, where,
                fmt::format("declares {} {} but only {} bytes follow, room for at most {}", count, what, remaining,
                            remaining / min_bytes));
}

bool LineReader::next(std::string_view& line) {
  if (p_ >= end_) return false;
  const char* start = p_;
  const char* nl = static_cast<const char*>(std::memchr(p_, '\n', static_cast<std::size_t>(end_ - p_)));
  const char* stop = nl ? nl : end_;
  p_ = nl ? nl + 1 : end_;
  if (stop > start && stop[-1] == '\r') --stop;
  line = std::string_view(start, static_cast<std::size_t>(stop - start));
  ++line_;
  return true;
}

void split_ws(std::string_view line, std::vector<std::string_view>& out) {
  out.clear();
  std::size_t i = 0;
  const std::size_t n = line.size();
  while (i < n) {
    while (i < n && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r' || line[i] == '\f' || line[i] == '\v')) ++i;
    std::size_t j = i;
    while (j < n && !(line[j] == ' ' || line[j] == '\t' || line[j] == '\r' || line[j] == '\f' || line[j] == '\v')) ++j;
    if (j > i) out.push_back(line.substr(i, j - i));
    i = j;
  }
}

double parse_double(std::string_view t, const std::string& file, std::size_t line, std::string_view what) {
  double v = 0;
  const char* b = t.data();
  const char* e = t.data() + t.size();
  if (!t.empty() && *b == '+') ++b;
  auto [ptr, ec] = std::from_chars(b, e, v);
  if (ec == std::errc::result_out_of_range) {
    throw Error(file, line_at(line), fmt::format("{} '{}' is out of range", what, t));
  }
  if (ec != std::errc() || ptr != e) {
    // from_chars does not take "nan"/"inf" spelled by other tools in every case; try them.
    std::string lower(t);
    for (auto& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (lower == "nan" || lower == "-nan" || lower == "+nan") return std::numeric_limits<double>::quiet_NaN();
    throw Error(file, line_at(line), fmt::format("{} '{}' is not a number", what, t));
  }
  return v;
}

long long parse_integer(std::string_view t, const std::string& file, std::size_t line, std::string_view what) {
  long long v = 0;
  const char* b = t.data();
  const char* e = t.data() + t.size();
  if (!t.empty() && *b == '+') ++b;
  auto [ptr, ec] = std::from_chars(b, e, v);
  if (ec != std::errc() || ptr != e)
    throw Error(file, line_at(line), fmt::format("{} '{}' is not an integer", what, t));
  return v;
}

int organized_size(std::string_view token, const std::string& file, std::size_t line, std::string_view what) {
  const long long v = parse_integer(token, file, line, what);
  if (v < 1 || v > 65535) throw Error(file, line_at(line), fmt::format("{} {} is not an image size (1..65535)", what, v));
  return static_cast<int>(v);
}

double checked_for_type(double v, ScalarType type, const std::string& path, std::string_view what) {
  auto in_range = [&](double lo, double hi) { return v >= lo && v <= hi && v == std::floor(v); };
  bool ok = true;
  switch (type) {
    case ScalarType::Int8: ok = in_range(-128, 127); break;
    case ScalarType::UInt8: ok = in_range(0, 255); break;
    case ScalarType::Int16: ok = in_range(-32768, 32767); break;
    case ScalarType::UInt16: ok = in_range(0, 65535); break;
    case ScalarType::Int32: ok = in_range(-2147483648.0, 2147483647.0); break;
    case ScalarType::UInt32: ok = in_range(0, 4294967295.0); break;
    case ScalarType::Float32:
    case ScalarType::Float64: break;
  }
  if (!ok)
    throw Error(path, std::string(what), fmt::format("value {} does not fit type {}", v, ply_type_name(type)));
  return v;
}

double load_as_double(const char* p, ScalarType type, bool swap) {
  switch (type) {
    case ScalarType::Int8: return load_scalar<std::int8_t>(p, false);
    case ScalarType::UInt8: return load_scalar<std::uint8_t>(p, false);
    case ScalarType::Int16: return load_scalar<std::int16_t>(p, swap);
    case ScalarType::UInt16: return load_scalar<std::uint16_t>(p, swap);
    case ScalarType::Int32: return load_scalar<std::int32_t>(p, swap);
    case ScalarType::UInt32: return load_scalar<std::uint32_t>(p, swap);
    case ScalarType::Float32: return load_scalar<float>(p, swap);
    case ScalarType::Float64: return load_scalar<double>(p, swap);
  }
  return 0;
}

namespace {
template <typename T>
void store_scalar(char* p, T v, bool swap) {
  char* b = reinterpret_cast<char*>(&v);
  if (swap)
    for (std::size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(b[i], b[sizeof(T) - 1 - i]);
  std::memcpy(p, &v, sizeof(T));
}
}  // namespace

void store_from_double(char* p, double v, ScalarType type, bool swap) {
  switch (type) {
    case ScalarType::Int8: store_scalar(p, static_cast<std::int8_t>(v), false); break;
    case ScalarType::UInt8: store_scalar(p, static_cast<std::uint8_t>(v), false); break;
    case ScalarType::Int16: store_scalar(p, static_cast<std::int16_t>(v), swap); break;
    case ScalarType::UInt16: store_scalar(p, static_cast<std::uint16_t>(v), swap); break;
    case ScalarType::Int32: store_scalar(p, static_cast<std::int32_t>(v), swap); break;
    case ScalarType::UInt32: store_scalar(p, static_cast<std::uint32_t>(v), swap); break;
    case ScalarType::Float32: store_scalar(p, static_cast<float>(v), swap); break;
    case ScalarType::Float64: store_scalar(p, v, swap); break;
  }
}

}  // namespace scanpipe::detail
