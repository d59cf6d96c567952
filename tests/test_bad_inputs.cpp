// The bad-input table: every reader, every option class, every recording fault and every
// output fault, run through the `scanpipe` command as a user would. Each row asserts the
// exit code, that the message names the file, the field and the problem, and that the
// run left the folder exactly as it found it (no file under a final name, no temporary,
// an older output untouched).
#include <gtest/gtest.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "core/io.hpp"
#include "support.hpp"

namespace fs = std::filesystem;
using namespace scanpipe;
using namespace scanpipe::test;
using nlohmann::json;

namespace {


std::string binary(const std::string& header, std::initializer_list<float> values) {
  std::string s = header;
  for (float v : values) s.append(reinterpret_cast<const char*>(&v), 4);
  return s;
}

template <typename T>
std::string bytes_of(T v) {
  return std::string(reinterpret_cast<const char*>(&v), sizeof(T));
}

const std::string kPlyHead = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
const std::string kPcdHead = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";
const std::string kBinPly = "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n";

struct Row {
  const char* name;
  // Writes the inputs into the folder; returns the command's arguments ({d} is the folder).
  std::function<std::string(const fs::path&)> setup;
  int exit_code;
  std::vector<std::string> message;  // each must appear in stderr ({d} is the folder)
};

std::string subst(std::string s, const fs::path& d) {
  for (std::size_t at; (at = s.find("{d}")) != std::string::npos;) s.replace(at, 3, d.string());
  return s;
}

void run_row(const Row& row) {
  SCOPED_TRACE(row.name);
  Scratch s;
  const std::string args = subst(row.setup(s.dir()), s.dir());
  const auto before = snapshot(s.dir());
  const RunResult r = run_scanpipe(args);
  EXPECT_EQ(r.exit_code, row.exit_code) << args << "\n" << r.err;
  for (const auto& part : row.message) EXPECT_NE(r.err.find(subst(part, s.dir())), std::string::npos) << "'" << subst(part, s.dir()) << "' not in: " << r.err;
  for (const char* internal : {"stoul", "_M_", "json.exception", "bad_alloc", "basic_string", "terminate"})
    EXPECT_EQ(r.err.find(internal), std::string::npos) << "internal words in: " << r.err;
  EXPECT_EQ(snapshot(s.dir()), before) << "the failed run changed the folder: " << args;
}

std::string file(const fs::path& d, const std::string& name, const std::string& content) {
  write_text((d / name).string(), content);
  return (d / name).string();
}

// ---- readers ----------------------------------------------------------------------
const Row kReaderRows[] = {
    {"ply: a float face-list count (the SIGBUS file)",
     [](const fs::path& d) {
       return "info " + file(d, "a.ply", binary(kBinPly + "element face 1\nproperty list float int vertex_indices\nend_header\n",
                                              {0, 0, 0, 1, 0, 0, 0, 1, 0, std::numeric_limits<float>::quiet_NaN()}));
     },
     1, {"{d}/a.ply", "line 8", "list 'vertex_indices'", "count type must be an integer"}},
    {"ply: a double face-list count of 2^62",
     [](const fs::path& d) {
       return "info " + file(d, "a.ply", binary(kBinPly + "element face 1\nproperty list double int vertex_indices\nend_header\n",
                                              {0, 0, 0, 1, 0, 0, 0, 1, 0}) + bytes_of<double>(4611686018427387904.0));
     },
     1, {"{d}/a.ply", "line 8", "count type must be an integer type, not double"}},
    {"ply: a list count of 2^31 entries",
     [](const fs::path& d) {
       return "info " + file(d, "a.ply", binary(kBinPly + "element face 1\nproperty list uint int vertex_indices\nend_header\n",
                                              {0, 0, 0, 1, 0, 0, 0, 1, 0}) + bytes_of<std::uint32_t>(1u << 31) + std::string(12, '\0'));
     },
     1, {"{d}/a.ply", "byte 204", "face 0", "declares 2147483648 entries"}},
    {"ply: 1e10 binary vertices",
     [](const fs::path& d) {
       return "info " + file(d, "a.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 10000000000\nproperty float x\nproperty float y\n"
                                         "property float z\nend_header\n" + std::string(24, '\0'));
     },
     1, {"{d}/a.ply", "10000000000 vertices", "do not fit"}},
    {"ply: 1e10 ascii vertices",
     [](const fs::path& d) {
       return "info " + file(d, "a.ply", "ply\nformat ascii 1.0\nelement vertex 10000000000\nproperty float x\nproperty float y\nproperty float z\n"
                                         "end_header\n1 2 3\n");
     },
     1, {"{d}/a.ply", "element vertex", "declares 10000000000 vertices"}},
    {"ply: fewer vertices declared than lines",
     [](const fs::path& d) { return "info " + file(d, "a.ply", kPlyHead + "0 0 0\n1 1 1\n2 2 2\n"); },
     1, {"{d}/a.ply", "line 10", "data continues after the last record"}},
    {"ply: a second vertex element",
     [](const fs::path& d) {
       return "info " + file(d, "a.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
                                         "element vertex 1\nend_header\n0 0 0\n");
     },
     1, {"{d}/a.ply", "line 7", "a second 'vertex' element"}},
    {"ply: trailing binary bytes",
     [](const fs::path& d) { return "info " + file(d, "a.ply", binary(kBinPly + "end_header\n", {0, 0, 0, 1, 0, 0, 0, 1, 0, 7})); },
     1, {"{d}/a.ply", "4 bytes follow the last element"}},
    {"ply: a property named twice",
     [](const fs::path& d) {
       return "info " + file(d, "a.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float x\nproperty float y\n"
                                         "property float z\nend_header\n0 0 0 0\n");
     },
     1, {"{d}/a.ply", "line 5", "property 'x'", "declared twice"}},
    {"ply: a NaN coordinate", [](const fs::path& d) { return "info " + file(d, "a.ply", kPlyHead + "0 0 0\nnan 1 1\n"); },
     1, {"{d}/a.ply", "line 9", "vertex 1", "NaN or infinite"}},
    {"ply: a word for a number", [](const fs::path& d) { return "info " + file(d, "a.ply", kPlyHead + "0 0 0\n1 one 1\n"); },
     1, {"{d}/a.ply", "line 9", "'one' is not a number"}},
    {"ply: a value beyond its type",
     [](const fs::path& d) {
       return "info " + file(d, "a.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
                                         "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n0 0 0 300 0 0\n");
     },
     1, {"{d}/a.ply", "line 11", "red", "does not fit type uchar"}},
    {"ply: no end_header", [](const fs::path& d) { return "info " + file(d, "a.ply", "ply\nformat ascii 1.0\nelement vertex 1\n"); },
     1, {"{d}/a.ply", "header", "ends before 'end_header'"}},
    {"ply: a face index past the vertices",
     [](const fs::path& d) {
       return "info " + file(d, "a.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                                         "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n");
     },
     1, {"{d}/a.ply", "line 13", "face index 9 outside 0..2"}},
    {"ply: truncated binary body", [](const fs::path& d) { return "info " + file(d, "a.ply", binary(kBinPly + "end_header\n", {0, 0, 0, 1})); },
     1, {"{d}/a.ply", "truncated binary body"}},
    {"ply: an empty file", [](const fs::path& d) { return "info " + file(d, "a.ply", ""); }, 1, {"{d}/a.ply", "not a PLY file"}},
    {"pcd: WIDTH x HEIGHT overflows",
     [](const fs::path& d) { return "info " + file(d, "a.pcd", kPcdHead + "WIDTH 4294967296\nHEIGHT 4294967296\nDATA ascii\n"); },
     1, {"{d}/a.pcd", "WIDTH x HEIGHT", "overflows"}},
    {"pcd: 1e10 points", [](const fs::path& d) { return "info " + file(d, "a.pcd", kPcdHead + "WIDTH 10000000000\nHEIGHT 1\nDATA ascii\n1 2 3\n"); },
     1, {"{d}/a.pcd", "declares 10000000000 points"}},
    {"pcd: fewer points declared than lines",
     [](const fs::path& d) { return "info " + file(d, "a.pcd", kPcdHead + "WIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n4 5 6\n"); },
     1, {"{d}/a.pcd", "line 10", "data continues after the 1 points"}},
    {"pcd: trailing binary bytes",
     [](const fs::path& d) { return "info " + file(d, "a.pcd", binary(kPcdHead + "WIDTH 1\nHEIGHT 1\nDATA binary\n", {1, 2, 3, 4})); },
     1, {"{d}/a.pcd", "4 bytes follow the 1 points"}},
    {"pcd: a second WIDTH",
     [](const fs::path& d) { return "info " + file(d, "a.pcd", kPcdHead + "WIDTH 1\nWIDTH 2\nHEIGHT 1\nDATA ascii\n1 2 3\n"); },
     1, {"{d}/a.pcd", "line 7", "a second WIDTH line"}},
    {"pcd: SIZE 3", [](const fs::path& d) { return "info " + file(d, "a.pcd", "VERSION 0.7\nFIELDS x y z\nSIZE 4 3 4\n"); },
     1, {"{d}/a.pcd", "line 3", "SIZE 3 is not 1, 2, 4 or 8"}},
    {"pcd: COUNT 0", [](const fs::path& d) { return "info " + file(d, "a.pcd", "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 0 1\n"); },
     1, {"{d}/a.pcd", "line 5", "COUNT 0 is outside"}},
    {"pcd: corrupt binary_compressed body",
     [](const fs::path& d) {
       return "info " + file(d, "a.pcd", kPcdHead + "WIDTH 2\nHEIGHT 1\nDATA binary_compressed\n" + bytes_of<std::uint32_t>(3) +
                                             bytes_of<std::uint32_t>(24) + std::string("\xe0\xff\xff", 3));
     },
     1, {"{d}/a.pcd", "binary_compressed body is corrupt"}},
    {"pcd: binary_compressed of the wrong size",
     [](const fs::path& d) {
       return "info " + file(d, "a.pcd", kPcdHead + "WIDTH 2\nHEIGHT 1\nDATA binary_compressed\n" + bytes_of<std::uint32_t>(2) +
                                             bytes_of<std::uint32_t>(20) + std::string("\x00\x01", 2));
     },
     1, {"{d}/a.pcd", "uncompressed size 20 is not 2 points of 12 bytes"}},
    {"pcd: an organized size of no image",
     [](const fs::path& d) { return "info " + file(d, "a.pcd", "# scanpipe_organized 70000 2\n" + kPcdHead + "WIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n"); },
     1, {"{d}/a.pcd", "line 1", "organized width 70000 is not an image size"}},
    {"pcd: unknown DATA", [](const fs::path& d) { return "info " + file(d, "a.pcd", kPcdHead + "WIDTH 1\nHEIGHT 1\nDATA lzma\n"); },
     1, {"{d}/a.pcd", "line 8", "unknown DATA 'lzma'"}},
    {"pcd: NaN in an unorganized cloud",
     [](const fs::path& d) { return "info " + file(d, "a.pcd", kPcdHead + "WIDTH 2\nHEIGHT 1\nDATA ascii\n1 2 3\nnan 0 0\n"); },
     1, {"{d}/a.pcd", "line 10", "point 1", "NaN or infinite"}},
    {"xyz: a first line that is no count", [](const fs::path& d) { return "info " + file(d, "a.xyz", "hello\n1 2 3\n"); },
     1, {"{d}/a.xyz", "line 1", "point count 'hello' is not an integer"}},
    {"xyz: a count of 1e10", [](const fs::path& d) { return "info " + file(d, "a.xyz", "10000000000\n1 2 3\n"); },
     1, {"{d}/a.xyz", "line 1", "declares 10000000000 points, the file holds 1"}},
    {"xyz: a count that disagrees", [](const fs::path& d) { return "info " + file(d, "a.xyz", "3\n1 2 3\n4 5 6\n"); },
     1, {"{d}/a.xyz", "line 1", "declares 3 points, the file holds 2"}},
    {"xyz: four values", [](const fs::path& d) { return "info " + file(d, "a.xyz", "1 2 3 4\n"); },
     1, {"{d}/a.xyz", "line 1", "expected 3 (x y z) or 6"}},
    {"xyz: a ragged line", [](const fs::path& d) { return "info " + file(d, "a.xyz", "1 2 3\n4 5\n"); },
     1, {"{d}/a.xyz", "line 2", "expected 3 values like the first point, found 2"}},
    {"xyz: an infinite coordinate", [](const fs::path& d) { return "info " + file(d, "a.xyz", "1 2 3\n1e400 0 0\n"); },
     1, {"{d}/a.xyz", "line 2", "out of range"}},
    {"xyzrgb: a colour beyond 0..1", [](const fs::path& d) { return "info " + file(d, "a.xyzrgb", "1 2 3 0.5 2 0\n"); },
     1, {"{d}/a.xyzrgb", "line 1", "colour g = 2 is outside 0..1"}},
    {"xyzn: three values", [](const fs::path& d) { return "info " + file(d, "a.xyzn", "1 2 3\n"); },
     1, {"{d}/a.xyzn", "line 1", "expected 6 values (x y z nx ny nz)"}},
    {"off: 1e8 vertices", [](const fs::path& d) { return "info " + file(d, "a.off", "OFF\n100000000 0 0\n0 0 0\n"); },
     1, {"{d}/a.off", "line 2", "declares 100000000 vertices"}},
    {"off: 1e10 vertices", [](const fs::path& d) { return "info " + file(d, "a.off", "OFF\n10000000000 0 0\n0 0 0\n"); },
     1, {"{d}/a.off", "line 2", "10000000000 vertices: more than 32-bit indices reach"}},
    {"off: fewer faces declared than lines",
     [](const fs::path& d) { return "info " + file(d, "a.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 2 1 0\n"); },
     1, {"{d}/a.off", "line 7", "data continues after the 3 vertices and 1 faces"}},
    {"off: a face index past the vertices", [](const fs::path& d) { return "info " + file(d, "a.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n"); },
     1, {"{d}/a.off", "line 6", "vertex index 5 outside 0..2"}},
    {"off: a vertex of two values", [](const fs::path& d) { return "info " + file(d, "a.off", "OFF\n1 0 0\n0 0\n"); },
     1, {"{d}/a.off", "line 3", "vertex 0 has 2 values"}},
    {"off: another keyword", [](const fs::path& d) { return "info " + file(d, "a.off", "OFX\n1 0 0\n0 0 0\n"); },
     1, {"{d}/a.off", "line 1", "not an OFF file"}},
    {"an unknown extension", [](const fs::path& d) { return "info " + file(d, "a.obj", "v 0 0 0\n"); },
     1, {"{d}/a.obj", "unknown file format '.obj'"}},
};

// ---- paths given as inputs ------------------------------------------------------------
const Row kPathRows[] = {
    {"a named pipe",
     [](const fs::path& d) {
       ::mkfifo((d / "p.ply").c_str(), 0600);
       return "info {d}/p.ply";
     },
     2, {"{d}/p.ply", "named pipe"}},
    {"a loop of symbolic links",
     [](const fs::path& d) {
       fs::create_symlink(d / "b.ply", d / "a.ply");
       fs::create_symlink(d / "a.ply", d / "b.ply");
       return "info {d}/a.ply";
     },
     2, {"{d}/a.ply", "a loop of symbolic links"}},
    {"a folder for a file",
     [](const fs::path& d) {
       fs::create_directory(d / "f.ply");
       return "info {d}/f.ply";
     },
     2, {"{d}/f.ply", "is a folder, not a file"}},
    {"a missing file", [](const fs::path&) { return "info {d}/none.ply"; }, 2, {"{d}/none.ply", "no such file"}},
    {"a missing recording", [](const fs::path&) { return "reconstruct {d}/none -o {d}/c.ply"; }, 2, {"{d}/none", "no such folder"}},
};

// ---- options: zero, negative, NaN, inf, huge, tiny, wrong type, duplicate, conflicting -
std::string cloud(const fs::path& d) {
  PointCloud c;
  for (int i = 0; i < 400; ++i) c.positions.emplace_back(i % 20, i / 20, 0.1 * std::sin(i));
  write_cloud((d / "in.ply").string(), c);
  return (d / "in.ply").string();
}

const Row kOptionRows[] = {
    {"--interval nan", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval nan --normal-tol 0.3"; },
     2, {"--interval", "NaN is not allowed"}},
    {"--interval inf", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval inf --normal-tol 0.3"; },
     2, {"--interval", "'inf' is out of range"}},
    {"--interval 1e400", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 1e400 --normal-tol 0.3"; },
     2, {"--interval", "'1e400' is out of range"}},
    {"--interval 0", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 0 --normal-tol 0.3"; },
     2, {"--interval", "0 is not positive"}},
    {"--interval -1", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval -1 --normal-tol 0.3"; },
     2, {"--interval", "-1 is not positive"}},
    {"--interval 1e-300 (tiny)", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 1e-300 --normal-tol 0.3"; },
     1, {"{d}/in.ply", "interval", "1e-300 is too small for the cloud's extent"}},
    {"--interval word", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval wide --normal-tol 0.3"; },
     2, {"--interval", "'wide' is not a number"}},
    {"--normal-tol 4", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 1 --normal-tol 4"; },
     2, {"--normal-tol", "4 is outside"}},
    {"--target 0", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --target 0 --normal-tol 0.3"; },
     2, {"--target", "0 is not positive"}},
    {"--target -5", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --target -5 --normal-tol 0.3"; },
     2, {"--target", "-5 is not positive"}},
    {"--target and --interval", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --target 50 --interval 1 --normal-tol 0.3"; },
     2, {"--target", "or --interval DT"}},
    {"--ratio and --target", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --target 50 --ratio 10%"; },
     2, {"--target", "give one of"}},
    {"--ratio 150%", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --ratio 150%"; },
     2, {"--ratio", "150% is not a share in (0, 1]"}},
    {"--ratio 0", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --ratio 0"; },
     2, {"--ratio", "0 is not a share"}},
    {"--ratio ten%", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --ratio ten%"; },
     2, {"--ratio", "'ten' is not a number"}},
    {"--target above the count", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --target 5000 --normal-tol 0.3"; },
     1, {"{d}/in.ply", "5000 points asked of a cloud of 400"}},
    {"--count-fill without a target", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 1 --count-fill 0.1"; },
     2, {"--count-fill", "add --target N or --ratio SHARE"}},
    {"--count-fill 1", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --ratio 10% --count-fill 1"; },
     2, {"--count-fill", "outside 0..0.99"}},
    {"--interval given twice", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 1 --interval 2 --normal-tol 0.3"; },
     2, {"--interval"}},
    {"--sigma-c nan", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 1 --normal-tol 0.3 --denoise --sigma-c nan"; },
     2, {"--sigma-c", "NaN is not allowed"}},
    {"--sigma-c without --denoise", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 1 --normal-tol 0.3 --sigma-c 1"; },
     2, {"--sigma-c", "add --denoise"}},
    {"--seed with the voxel method", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --method voxel --interval 1 --seed 3"; },
     2, {"--seed", "applies to --method random only"}},
    {"--interval with the hierarchy method", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --method hierarchy --interval 1"; },
     2, {"--interval", "takes no space interval"}},
    {"--viewpoint nan,0,0", [](const fs::path& d) { return "normals " + cloud(d) + " -o {d}/o.ply --viewpoint nan,0,0"; },
     2, {"--viewpoint", "NaN is not allowed"}},
    {"--k 2", [](const fs::path& d) { return "normals " + cloud(d) + " -o {d}/o.ply --k 2"; }, 2, {"--k", "2 is outside 3..1000"}},
    {"--threads -1", [](const fs::path& d) { return "--threads -1 info " + cloud(d); }, 2, {"--threads", "-1 is negative"}},
    {"--min-contrast nan", [](const fs::path& d) {
       fs::create_directory(d / "rec");
       return "reconstruct {d}/rec -o {d}/o.ply --min-contrast nan";
     },
     2, {"--min-contrast", "NaN is not allowed"}},
    {"--scale nan", [](const fs::path&) { return "sim render --scene " + data_file("meshes/cube.off") + " --scale nan -o {d}/r"; },
     2, {"--scale", "NaN is not allowed"}},
    {"--scale without --scene", [](const fs::path&) { return "sim render --scale 3 -o {d}/r"; }, 2, {"--scale", "applies to a --scene mesh"}},
    {"sample -n huge", [](const fs::path&) { return "sample " + data_file("meshes/cube.off") + " -n 1e30 -o {d}/o.ply"; }, 2, {"--count", "1e30"}},
    {"a two-point cloud's normals",
     [](const fs::path& d) { return "normals " + file(d, "two.xyz", "0 0 0\n1 0 0\n") + " -o {d}/o.ply"; },
     1, {"{d}/two.xyz", "has 2 points", "3 at least"}},
    {"coordinates near 1e300",
     [](const fs::path& d) { return "simplify " + file(d, "far.xyz", "1e300 0 0 0 0 1\n-1e300 0 0 0 0 1\n0 1 0 0 0 1\n0 2 0 0 0 1\n") +
                                    " -o {d}/o.ply --target 2 --normal-tol 0.3"; },
     1, {"{d}/far.xyz", "point 0", "beyond +-1e150"}},
    {"config: a duplicate key",
     [](const fs::path& d) { return "--config " + file(d, "c.yaml", "simplify:\n  interval: 1\n  interval: 2\n") + " info " + cloud(d); },
     2, {"{d}/c.yaml", "line 3", "key simplify.interval given twice (first on line 2)"}},
    {"config: a NaN value",
     [](const fs::path& d) { return "--config " + file(d, "c.yaml", "simplify:\n  interval: .nan\n  normal-tol: 0.3\n") + " simplify " + cloud(d) + " -o {d}/o.ply"; },
     2, {"{d}/c.yaml", "line 2", "key simplify.interval", "'.nan' is not a number"}},
    {"config: a key of no option", [](const fs::path& d) { return "--config " + file(d, "c.yaml", "simplify:\n  intervall: 1\n") + " info " + cloud(d); },
     2, {"{d}/c.yaml", "line 2", "simplify.intervall: no such option"}},
    {"rig: a duplicate key",
     [](const fs::path& d) { return "sim render --rig " + file(d, "r.yaml", "camera:\n  width: 64\n  width: 128\n") + " -o {d}/r"; },
     1, {"{d}/r.yaml", "line 3", "key camera.width given twice"}},
    {"rig: a NaN focal length", [](const fs::path& d) { return "sim render --rig " + file(d, "r.yaml", "camera:\n  fx: .nan\n") + " -o {d}/r"; },
     1, {"{d}/r.yaml", "line 2", "key camera.fx", "not a finite number"}},
    {"rig: not a map", [](const fs::path& d) { return "sim render --rig " + file(d, "r.yaml", "- 1\n- 2\n") + " -o {d}/r"; },
     1, {"{d}/r.yaml", "must be a map"}},
};

// ---- outputs: missing folder, a folder, output = input, unknown extension ------------
const Row kOutputRows[] = {
    {"simplify --report into a missing folder",
     [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 2 --normal-tol 0.3 --report {d}/none/r.json"; },
     1, {"{d}/none/r.json", "does not exist"}},
    {"eval --mesh-out into a missing folder",
     [](const fs::path& d) { return "eval " + cloud(d) + " {d}/in.ply --mesh-out {d}/none/m.ply --report {d}/r.json"; },
     1, {"{d}/none/m.ply", "does not exist"}},
    {"an output that is a folder",
     [](const fs::path& d) {
       fs::create_directory(d / "o.ply");
       return "convert " + cloud(d) + " {d}/o.ply";
     },
     1, {"{d}/o.ply", "is a folder"}},
    {"output = input", [](const fs::path& d) { return "convert " + cloud(d) + " {d}/in.ply"; }, 1, {"{d}/in.ply", "is also an input"}},
    {"output = input through another name",
     [](const fs::path& d) {
       const std::string in = cloud(d);
       fs::create_symlink(in, d / "alias.ply");
       return "normals " + in + " -o {d}/alias.ply";
     },
     1, {"{d}/alias.ply", "is also an input"}},
    {"an unknown output extension", [](const fs::path& d) { return "convert " + cloud(d) + " {d}/o.stl"; }, 1, {"{d}/o.stl", "unknown file format"}},
    {"a report that is no .json", [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.ply --interval 2 --normal-tol 0.3 --report {d}/r.txt"; },
     1, {"{d}/r.txt", "must end in .json"}},
    {"a recording over a folder that is none",
     [](const fs::path& d) {
       fs::create_directory(d / "mine");
       write_text((d / "mine" / "notes.txt").string(), "keep me");
       return "sim render --scene " + data_file("meshes/cube.off") + " --scale 60 -o {d}/mine";
     },
     1, {"{d}/mine", "is not a recording", "refusing to replace it"}},
    {"the same output named twice",
     [](const fs::path& d) { return "simplify " + cloud(d) + " -o {d}/o.json --interval 2 --normal-tol 0.3 --report {d}/o.json"; },
     1, {"{d}/o.json"}},
};

}  // namespace

TEST(BadInputTable, Readers) {
  for (const auto& row : kReaderRows) run_row(row);
}
TEST(BadInputTable, PathsGivenAsInputs) {
  for (const auto& row : kPathRows) run_row(row);
}
TEST(BadInputTable, Options) {
  for (const auto& row : kOptionRows) run_row(row);
}
TEST(BadInputTable, Outputs) {
  for (const auto& row : kOutputRows) run_row(row);
}

TEST(BadInputTable, ErrorsAreJsonWithJson) {
  Scratch s;
  const std::string bad = s.path("a.ply");
  write_text(bad, kPlyHead + "0 0 0\n");
  const RunResult r = run_scanpipe("info " + bad + " --json");
  EXPECT_EQ(r.exit_code, 1);
  const json j = json::parse(r.out);
  EXPECT_EQ(j["error"]["file"], bad);
  EXPECT_EQ(j["error"]["exit_code"], 1);
  EXPECT_NE(j["error"]["problem"].get<std::string>().find("file ends after 1 of 2"), std::string::npos) << j.dump();
  const RunResult u = run_scanpipe("--json simplify " + bad + " -o x.ply --interval nan");
  EXPECT_EQ(u.exit_code, 2);
  EXPECT_EQ(json::parse(u.out)["error"]["kind"], "usage");
}
