#include "support.hpp"

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>
#include <thread>

namespace scanpipe::test {

std::string data_file(const std::string& relative) {
  const std::filesystem::path p = std::filesystem::path(SCANPIPE_DATA_DIR) / relative;
  if (!std::filesystem::exists(p))
    ADD_FAILURE() << p << " is missing: run scripts/setup.sh (it extracts CGAL's demo data)";
  return p.string();
}

Scratch::Scratch() {
  static int counter = 0;
  dir_ = std::filesystem::temp_directory_path() /
         ("scanpipe-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
  std::filesystem::remove_all(dir_);
  std::filesystem::create_directories(dir_);
}
Scratch::~Scratch() {
  std::error_code ec;
  std::filesystem::remove_all(dir_, ec);
}

void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary);
  f << text;
}

std::map<std::string, std::string> snapshot(const std::filesystem::path& dir) {
  std::map<std::string, std::string> files;
  if (!std::filesystem::exists(dir)) return files;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir)) {
    const auto st = e.symlink_status();
    files[e.path().lexically_relative(dir).string()] = std::filesystem::is_regular_file(st) ? read_text(e.path().string())
                                                       : std::filesystem::is_directory(st) ? "<folder>"
                                                                                           : "<special>";
  }
  return files;
}

std::string read_text(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

RunResult run_scanpipe(const std::string& args) {
  Scratch s;
  const std::string out = s.path("out"), err = s.path("err");
  const std::string cmd = std::string(SCANPIPE_BIN) + " " + args + " >" + out + " 2>" + err + " </dev/null";
  const int status = std::system(cmd.c_str());
  RunResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = read_text(out);
  r.err = read_text(err);
  return r;
}

pid_t spawn(const std::vector<std::string>& args, const std::string& err, const std::string& program) {
  const std::string exe = program.empty() ? SCANPIPE_BIN : program;
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int fd = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 2);
    const int null = ::open("/dev/null", O_RDWR);
    ::dup2(null, 1);
    ::dup2(null, 0);
    std::vector<char*> argv{const_cast<char*>(exe.c_str())};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execvp(exe.c_str(), argv.data());
    ::_exit(127);
  }
  return pid;
}

int wait_exit(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 1000 + WTERMSIG(status);
}

bool wait_for(const std::function<bool()>& ready, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    if (ready()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

std::string loopback_alias(int n) {
  const std::string a = "127.0.0." + std::to_string(n);
  const int rc = std::system(("ip addr add " + a + "/8 dev lo 2>/dev/null; ip -o addr show dev lo | grep -q ' " + a + "/'").c_str());
  return rc == 0 ? a : "127.0.0.1";
}

PointCloud full_cloud(std::size_t n) {
  PointCloud c;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(-10, 10);
  for (std::size_t i = 0; i < n; ++i) {
    // Values exactly representable in float, so Float32 storage is lossless.
    c.positions.emplace_back(u(rng), u(rng), u(rng));
    c.normals.push_back(Eigen::Vector3d(u(rng), u(rng), u(rng)).cast<float>().cast<double>());
    c.colors.push_back({static_cast<std::uint8_t>(i % 256), static_cast<std::uint8_t>((i * 7) % 256), 255});
    c.intensity.push_back(static_cast<float>(u(rng)));
    c.quality.push_back(static_cast<float>(u(rng)));
    c.pixels.emplace_back(static_cast<int>(i % 64), static_cast<int>(i / 64));
    c.view_ids.push_back(static_cast<int>(i % 3));
  }
  ScalarField label{"label", ScalarType::Int32, {}}, conf{"confidence", ScalarType::Float64, {}}, flag{"flag", ScalarType::UInt8, {}};
  for (std::size_t i = 0; i < n; ++i) {
    label.values.push_back(-static_cast<double>(i) * 3);
    conf.values.push_back(1.0 / 3.0 + static_cast<double>(i));
    flag.values.push_back(static_cast<double>(i % 2));
  }
  c.extras = {label, conf, flag};
  c.width = 64;
  c.height = static_cast<int>((n + 63) / 64);
  return c;
}

void expect_same_cloud(const PointCloud& a, const PointCloud& b) {
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.normals, b.normals);
  EXPECT_EQ(a.colors, b.colors);
  EXPECT_EQ(a.intensity, b.intensity);
  EXPECT_EQ(a.quality, b.quality);
  EXPECT_EQ(a.pixels, b.pixels);
  EXPECT_EQ(a.view_ids, b.view_ids);
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  ASSERT_EQ(a.extras.size(), b.extras.size());
  for (std::size_t i = 0; i < a.extras.size(); ++i) {
    EXPECT_EQ(a.extras[i].name, b.extras[i].name);
    EXPECT_EQ(a.extras[i].type, b.extras[i].type);
    EXPECT_EQ(a.extras[i].values, b.extras[i].values) << a.extras[i].name;
  }
}

}  // namespace scanpipe::test
