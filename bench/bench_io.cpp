// Binary PLY read and write throughput, as a ratio to moving the same bytes raw through
// the page cache (the target: within 2x of raw).
#include <cstdio>
#include <filesystem>

#include "bench_common.hpp"
#include "core/io.hpp"
#include "core/io_detail.hpp"
#include "core/memory.hpp"
#include "core/sampling.hpp"

using namespace scanpipe;

int main(int argc, char** argv) {
  scanpipe::keep_freed_memory();  // as the scanpipe command does
  const std::size_t n = argc > 1 ? std::stoul(argv[1]) : 2000000;
  const std::string dir = std::filesystem::temp_directory_path() / "scanpipe-bench-io";
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/cloud.ply", raw_path = dir + "/raw.bin";
  const PointCloud cloud = sample_mesh(read_mesh(bench::data_file("meshes/bunny00.off")), {n, 1, 0.0});
  write_cloud(path, cloud);
  // The baseline: the file's bytes read raw into a fresh buffer, as any loader must.
  auto raw = [&] {
    std::FILE* f = std::fopen(path.c_str(), "rb");
    std::fseek(f, 0, SEEK_END);
    std::vector<char> b(static_cast<std::size_t>(std::ftell(f)));
    std::fseek(f, 0, SEEK_SET);
    if (std::fread(b.data(), 1, b.size(), f) != b.size()) std::abort();
    std::fclose(f);
    return b;
  };
  const auto bytes = raw();
  const double mb = static_cast<double>(bytes.size()) / 1e6;

  const int reps = 7;
  const double raw_read = bench::median_seconds(reps, [&] { auto b = raw(); });
  const double ply_read = bench::median_seconds(reps, [&] { auto c = read_cloud(path); });
  const double raw_write = bench::median_seconds(reps, [&] {
    std::FILE* f = std::fopen(raw_path.c_str(), "wb");
    std::fwrite(bytes.data(), 1, bytes.size(), f);
    std::fclose(f);
  });
  const double ply_write = bench::median_seconds(reps, [&] { write_cloud(path, cloud); });

  std::printf("binary PLY, %zu points (x y z nx ny nz float, face_index int), %.1f MB, median of %d\n", n, mb, reps);
  std::printf("%-12s %10s %10s %12s %8s\n", "", "raw s", "ply s", "ply MB/s", "ratio");
  std::printf("%-12s %10.4f %10.4f %12.0f %8.2f\n", "read", raw_read, ply_read, mb / ply_read, ply_read / raw_read);
  std::printf("%-12s %10.4f %10.4f %12.0f %8.2f\n", "write", raw_write, ply_write, mb / ply_write, ply_write / raw_write);
  std::filesystem::remove_all(dir);
  return 0;
}
