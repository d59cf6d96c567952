// Interoperability with the tool users open our files in, against the real thing:
// Debian's Open3D 0.16 (python3-open3d), driven by tests/interop_open3d.py. Each way:
// what scanpipe writes, Open3D reads to the same values; what Open3D writes (binary,
// ascii and binary_compressed PCD, PLY, .xyzn, .xyzrgb, NOFF and CNOFF), scanpipe reads.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include <nlohmann/json.hpp>

#include "core/io.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;
using nlohmann::json;

namespace {

json open3d(const std::string& args) {
  const std::string cmd = "/usr/bin/python3 " + std::string(SCANPIPE_TESTS_DIR) + "/interop_open3d.py " + args + " </dev/null 2>/dev/null";
  std::FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return {};
  std::string out;
  char buf[1 << 16];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
  const int status = ::pclose(p);
  EXPECT_EQ(status, 0) << cmd;
  return json::parse(out, nullptr, false);
}

// A cloud in double precision that float storage changes: what Open3D 0.16 turned into
// zeros when PCD held 64-bit fields.
PointCloud scan_like(std::size_t n) {
  PointCloud c;
  c.storage.position = c.storage.normal = ScalarType::Float64;
  for (std::size_t i = 0; i < n; ++i) {
    const double a = 0.01 * static_cast<double>(i);
    c.positions.emplace_back(100 + std::cos(a) * 37.123456789, -20 + std::sin(a) * 11.5, 480.25 + a);
    c.normals.push_back(Eigen::Vector3d(std::cos(a), std::sin(a), 1).normalized());
    c.colors.push_back({static_cast<std::uint8_t>(i % 256), 40, static_cast<std::uint8_t>(255 - i % 256)});
  }
  return c;
}

void expect_positions(const json& got, const PointCloud& c, double tol) {
  ASSERT_EQ(got["points"].get<std::size_t>(), c.size());
  for (std::size_t i = 0; i < c.size(); ++i)
    for (int k = 0; k < 3; ++k) ASSERT_NEAR(got["positions"][i][k].get<double>(), c.positions[i][k], tol) << "point " << i;
}

}  // namespace

TEST(Open3d, ReadsWhatScanpipeWrites) {
  Scratch s;
  const PointCloud c = scan_like(300);
  const std::vector<std::pair<std::string, WriteOptions>> files{
      {"binary.pcd", encoding(true, false)}, {"ascii.pcd", encoding(false, false)}, {"binary.ply", encoding(true, false)},
      {"big_endian.ply", encoding(true, true)}, {"ascii.ply", encoding(false, false)}, {"cloud.xyzn", {}}, {"cloud.xyzrgb", {}}};
  std::string args = "read";
  for (const auto& [name, opt] : files) {
    write_cloud(s.path(name), c, opt);
    args += ' ';  // (not " " + path: GCC 12 warns falsely of an overlapping copy there)
    args += s.path(name);
  }
  const json got = open3d(args);
  ASSERT_TRUE(got.is_object()) << "Open3D printed no result";
  for (const auto& [name, opt] : files) {
    SCOPED_TRACE(name);
    const json& g = got[s.path(name)];
    // PCD keeps floats (what Open3D and PCL both read); the rest keep the doubles.
    expect_positions(g, c, name.ends_with(".pcd") ? 1e-4 : 1e-9);
    if (name != "cloud.xyzrgb") {
      ASSERT_EQ(g["normals"].size(), c.size());
      EXPECT_NEAR(g["normals"][7][1].get<double>(), c.normals[7][1], 1e-6);
    }
    if (name != "cloud.xyzn") {
      ASSERT_EQ(g["colors"].size(), c.size());
      EXPECT_NEAR(g["colors"][9][0].get<double>() * 255, c.colors[9][0], 0.01);
      EXPECT_NEAR(g["colors"][9][2].get<double>() * 255, c.colors[9][2], 0.01);
    }
  }
}

TEST(Open3d, ReadsOrganizedScansAsPclOrganized) {
  Scratch s;
  PointCloud c;
  c.width = 8;
  c.height = 5;
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 8; ++x)
      if ((x + y) % 3 != 0) {  // some pixels have no point
        c.positions.emplace_back(x * 0.5, y * 0.5, 300 + x);
        c.pixels.emplace_back(x, y);
      }
  write_cloud(s.path("scan.pcd"), c);
  const json got = open3d("read " + s.path("scan.pcd"))[s.path("scan.pcd")];
  EXPECT_EQ(got["points"], 40) << "a grid of 8 x 5 pixels";
  EXPECT_EQ(got["finite"].get<std::size_t>(), c.size()) << "NaN where a pixel has no point";
  const PointCloud back = read_cloud(s.path("scan.pcd"));
  EXPECT_TRUE(back.organized());
  EXPECT_EQ(back.pixels, c.pixels);
}

TEST(Open3d, ScanpipeReadsWhatOpen3dWrites) {
  Scratch s;
  const json written = open3d("write " + s.dir().string());
  ASSERT_TRUE(written.is_object() && written.size() == 9) << written.dump().substr(0, 200);
  for (const auto& [path, want] : written.items()) {
    SCOPED_TRACE(path);
    const bool mesh = path.ends_with(".off");
    const Mesh m = mesh ? read_mesh(path) : Mesh{read_cloud(path), {}};
    const PointCloud& c = m.vertices;
    ASSERT_EQ(c.size(), want["points"].get<std::size_t>());
    // PCD holds floats; Open3D prints 6 digits in ascii PLY and 10 in XYZ.
    const double tol = path.ends_with(".pcd") ? 1e-4 : path.ends_with("ascii.ply") ? 1e-3 : 1e-5;
    for (std::size_t i = 0; i < c.size(); ++i)
      for (int k = 0; k < 3; ++k) ASSERT_NEAR(c.positions[i][k], want["positions"][i][k].get<double>(), tol) << i;
    if (mesh) {
      EXPECT_EQ(m.triangles.size(), want["triangles"].get<std::size_t>());
    }
    if (!want["normals"].empty() && !path.ends_with(".xyzrgb")) {
      ASSERT_EQ(c.normals.size(), c.size());
      EXPECT_NEAR(c.normals[3][2], want["normals"][3][2].get<double>(), 1e-4);
    }
    if (!want["colors"].empty() && !path.ends_with(".xyzn")) {
      ASSERT_EQ(c.colors.size(), c.size());
      EXPECT_NEAR(c.colors[5][1], want["colors"][5][1].get<double>() * 255, 0.51);
    }
  }
}
