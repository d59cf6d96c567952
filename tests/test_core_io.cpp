// Readers and writers: lossless round trips, files other tools wrote, and bad files.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>

#include <fmt/format.h>
#include <filesystem>
#include <regex>
#include <vector>
#if __has_include(<malloc.h>)
#include <malloc.h>
#endif

#include "core/io.hpp"
#include "core/memory.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;
namespace fs = std::filesystem;

TEST(PlyRoundTrip, EveryEncodingKeepsEveryAttribute) {
  Scratch s;
  const PointCloud c = full_cloud(300);
  for (WriteOptions o : {encoding(true, false), encoding(true, true), encoding(false, false)}) {
    const std::string p = s.path("c.ply");
    write_cloud(p, c, o);
    expect_same_cloud(c, read_cloud(p));
  }
}

// Comments go into the header (PLY "comment", PCD "#"), one line each even when the text
// holds a line break, and the file reads back the same.
TEST(PlyRoundTrip, HeaderCommentsAreWrittenAndSkipped) {
  Scratch s;
  const PointCloud c = full_cloud(200);
  for (const char* name : {"c.ply", "c.pcd"}) {
    for (bool binary : {true, false}) {
      WriteOptions o = encoding(binary, false);
      o.comments = {"scanpipe test", "parameters {\"a\":1}\nsecond line"};
      write_cloud(s.path(name), c, o);
      const std::string text = read_text(s.path(name));
      const std::string lead = std::string(name) == "c.ply" ? "comment " : "# ";
      EXPECT_NE(text.find(lead + "scanpipe test\n"), std::string::npos) << name;
      EXPECT_NE(text.find(lead + "parameters {\"a\":1} second line\n"), std::string::npos) << name;
      EXPECT_EQ(read_cloud(s.path(name)).size(), c.size()) << name;
    }
  }
}

TEST(PlyRoundTrip, DoublePrecisionPositionsStayDouble) {
  Scratch s;
  PointCloud c;
  c.positions = {{0.1, 1.0 / 3.0, 1e-17}, {123456789.123456789, -2, 3}};
  c.storage.position = ScalarType::Float64;
  for (bool binary : {true, false}) {
    write_cloud(s.path("d.ply"), c, encoding(binary, false));
    const PointCloud r = read_cloud(s.path("d.ply"));
    EXPECT_EQ(r.positions, c.positions);
    EXPECT_EQ(r.storage.position, ScalarType::Float64);
  }
}

TEST(PlyRoundTrip, MeshFacesSurvive) {
  Scratch s;
  const Mesh m = read_off(data_file("meshes/fandisk.off"));
  for (bool binary : {true, false}) {
    write_mesh(s.path("m.ply"), m, encoding(binary, false));
    const Mesh r = read_ply(s.path("m.ply"));
    EXPECT_EQ(r.triangles, m.triangles);
    EXPECT_EQ(r.vertices.positions, m.vertices.positions);
  }
  write_mesh(s.path("m.off"), m);
  const Mesh o = read_off(s.path("m.off"));
  EXPECT_EQ(o.triangles, m.triangles);
  EXPECT_EQ(o.vertices.positions, m.vertices.positions);
}

TEST(PlyRead, AnyPropertyOrderAndType) {
  Scratch s;
  write_text(s.path("t.ply"),
             "ply\nformat ascii 1.0\ncomment hand written\nelement vertex 2\n"
             "property uchar blue\nproperty short z\nproperty int8 weird\nproperty double y\n"
             "property float x\nproperty uchar red\nproperty ushort green\nproperty uint16 pixel_u\n"
             "end_header\n3 -7 -1 2.5 1.5 200 65535 9\n4 8 127 -2.5 -1.5 100 0 10\n");
  const PointCloud c = read_cloud(s.path("t.ply"));
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c.positions[0], Eigen::Vector3d(1.5, 2.5, -7));
  EXPECT_EQ(c.positions[1], Eigen::Vector3d(-1.5, -2.5, 8));
  // green is ushort, so it is not a color: red/green/blue stay extras, as does the half
  // pixel pair (pixel_u without pixel_v).
  EXPECT_TRUE(c.colors.empty());
  EXPECT_TRUE(c.pixels.empty());
  ASSERT_NE(c.extra("weird"), nullptr);
  EXPECT_EQ(c.extra("weird")->values, (std::vector<double>{-1, 127}));
  EXPECT_EQ(c.extra("green")->type, ScalarType::UInt16);
  EXPECT_EQ(c.extra("pixel_u")->values, (std::vector<double>{9, 10}));
  // ...and they come back with their names and types.
  write_cloud(s.path("u.ply"), c);
  const PointCloud r = read_cloud(s.path("u.ply"));
  expect_same_cloud(c, r);
}

TEST(PlyRead, PolygonFacesBecomeTriangleFansAndOtherElementsAreSkipped) {
  Scratch s;
  write_text(s.path("q.ply"),
             "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
             "element face 1\nproperty list uchar int vertex_indices\nelement edge 1\nproperty int a\nproperty int b\n"
             "end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n0 1\n");
  const Mesh m = read_ply(s.path("q.ply"));
  ASSERT_EQ(m.triangles.size(), 2u);
  EXPECT_EQ(m.triangles[1], (std::array<std::uint32_t, 3>{0, 2, 3}));
}

TEST(CgalData, EveryPointSetAndMeshLoads) {
  std::size_t files = 0;
  for (const auto& dir : {"points_3", "meshes"}) {
    for (const auto& e : fs::directory_iterator(data_file(dir))) {
      const std::string p = e.path().string();
      const std::string ext = e.path().extension().string();
      if (ext != ".ply" && ext != ".xyz" && ext != ".off") continue;
      SCOPED_TRACE(p);
      if (e.path().filename() == "triangles.xyz") {  // a triangle soup, 9 numbers a line: not a point set
        expect_error([&] { read_cloud(p); }, {"line 1", "found 9"});
        continue;
      }
      PointCloud c;
      ASSERT_NO_THROW(c = read_cloud(p));
      EXPECT_GT(c.size(), 0u);
      // The header's count must match what was read: no silently short cloud.
      const std::string head = read_text(p).substr(0, 2000);
      std::smatch m;
      if (ext == ".ply" && std::regex_search(head, m, std::regex("element vertex (\\d+)"))) {
        EXPECT_EQ(c.size(), std::stoul(m[1]));
      }
      if (ext == ".off" && std::regex_search(head, m, std::regex("OFF\\s+(\\d+)"))) {
        EXPECT_EQ(c.size(), std::stoul(m[1]));
      }
      ++files;
    }
  }
  EXPECT_GE(files, 20u);
}

TEST(CgalData, KnownContents) {
  const PointCloud colors = read_cloud(data_file("points_3/colors.ply"));
  ASSERT_EQ(colors.size(), 3u);
  EXPECT_EQ(colors.colors.size(), 3u);
  EXPECT_EQ(colors.storage.position, ScalarType::Float64);
  EXPECT_EQ(colors.intensity.size(), 3u);  // an int property named intensity
  const PointCloud b9 = read_cloud(data_file("points_3/b9_training.ply"));
  ASSERT_NE(b9.extra("label"), nullptr);
  EXPECT_EQ(b9.extra("label")->type, ScalarType::Int32);
  const PointCloud kitten = read_cloud(data_file("points_3/kitten.xyz"));
  EXPECT_TRUE(kitten.has_normals());
  const Mesh fandisk = read_mesh(data_file("meshes/fandisk.off"));
  EXPECT_EQ(fandisk.vertices.size(), 6475u);  // the paper's fandisk (section 4.2)
  EXPECT_EQ(fandisk.triangles.size(), 12946u);
}

TEST(PcdRoundTrip, AsciiAndBinary) {
  Scratch s;
  const PointCloud c = full_cloud(200);
  // PCD keeps reals as 32-bit floats (what PCL and Open3D both read): the one Float64
  // field comes back rounded to float.
  PointCloud expected = c;
  for (auto& e : expected.extras)
    if (e.type == ScalarType::Float64) {
      e.type = ScalarType::Float32;
      for (auto& v : e.values) v = static_cast<float>(v);
    }
  for (bool binary : {true, false}) {
    write_cloud(s.path("c.pcd"), c, encoding(binary, false));
    expect_same_cloud(expected, read_cloud(s.path("c.pcd")));
  }
}

TEST(PcdWrite, OrganizedScansArePclOrganized) {
  Scratch s;
  const PointCloud c = full_cloud(200);  // 64 x 4 pixels, 200 of them with a point
  write_cloud(s.path("o.pcd"), c, encoding(false, false));
  const std::string text = read_text(s.path("o.pcd"));
  EXPECT_NE(text.find("WIDTH 64\nHEIGHT 4\n"), std::string::npos) << text.substr(0, 400);
  EXPECT_NE(text.find("POINTS 256\n"), std::string::npos);
  EXPECT_EQ(text.find("pixel_u"), std::string::npos) << "the grid gives the pixel";
  EXPECT_NE(text.find("nan nan nan"), std::string::npos) << "invalid pixels are NaN";
  const PointCloud back = read_cloud(s.path("o.pcd"));
  EXPECT_TRUE(back.organized());
  EXPECT_EQ(back.pixels, c.pixels);
  EXPECT_EQ(back.positions, c.positions);
  // Two points on one pixel cannot be a grid: written unorganized, pixels as fields.
  PointCloud twice = c;
  twice.pixels[1] = twice.pixels[0];
  write_cloud(s.path("u.pcd"), twice);
  const PointCloud flat = read_cloud(s.path("u.pcd"));
  EXPECT_EQ(flat.pixels, twice.pixels);
  EXPECT_EQ(flat.positions, twice.positions);
  EXPECT_EQ(flat.width, 64);
}

TEST(PcdRead, PclOrganizedCloudKeepsValidPixels) {
  Scratch s;
  write_text(s.path("o.pcd"),
             "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\n"
             "COUNT 1 1 1 1\nWIDTH 3\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6\nDATA ascii\n" +
                 fmt::format("0 0 1 {:.9g}\n", std::bit_cast<float>(0x00FF8040u)) +
                 "nan nan nan 0\n2 0 1 0\n0 1 1 0\nnan nan nan 0\n2 1 1 0\n");
  const PointCloud c = read_cloud(s.path("o.pcd"));
  ASSERT_EQ(c.size(), 4u);
  EXPECT_TRUE(c.organized());
  EXPECT_EQ(c.pixels[1], Eigen::Vector2i(2, 0));
  EXPECT_EQ(c.pixels[3], Eigen::Vector2i(2, 1));
  // PCL packs 0x00RRGGBB into the bits of a float.
  EXPECT_EQ(c.colors[0], (std::array<std::uint8_t, 3>{255, 128, 64}));
}

TEST(XyzRead, ThreeOrSixColumns) {
  Scratch s;
  write_text(s.path("a.xyz"), "# comment\n1 2 3\n\n4 5 6\n");
  EXPECT_EQ(read_cloud(s.path("a.xyz")).size(), 2u);
  write_text(s.path("b.xyz"), "1 2 3 0 0 1\n4 5 6 0 1 0\n");
  const PointCloud b = read_cloud(s.path("b.xyz"));
  EXPECT_EQ(b.normals[1], Eigen::Vector3d(0, 1, 0));
  write_cloud(s.path("c.xyz"), b);
  expect_same_cloud(b, read_cloud(s.path("c.xyz")));
}

// ---- bad files: a clear error naming the file, where, and what --------------------

TEST(BadFiles, UnknownFormat) {
  expect_error([] { read_cloud("/tmp/x.stl"); }, {"/tmp/x.stl", "unknown file format", ".stl"});
}

TEST(BadFiles, MissingFile) {
  expect_error([] { read_cloud("/nonexistent/a.ply"); }, {"/nonexistent/a.ply", "cannot open"});
}

TEST(BadFiles, TruncatedBinaryPly) {
  Scratch s;
  write_cloud(s.path("t.ply"), full_cloud(100));
  std::string bytes = read_text(s.path("t.ply"));
  write_text(s.path("t.ply"), bytes.substr(0, bytes.size() - 10));
  expect_error([&] { read_cloud(s.path("t.ply")); }, {s.path("t.ply"), "byte", "truncated binary body"});
}

TEST(BadFiles, TrailingBytesAfterBinaryPly) {
  Scratch s;
  write_cloud(s.path("t.ply"), full_cloud(10));
  write_text(s.path("t.ply"), read_text(s.path("t.ply")) + "junk");
  expect_error([&] { read_cloud(s.path("t.ply")); }, {"byte", "4 bytes follow"});
}

TEST(BadFiles, AsciiPlyCountMismatch) {
  Scratch s;
  write_text(s.path("c.ply"), "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                              "property float z\nend_header\n0 0 0\n1 1 1\n");
  expect_error([&] { read_cloud(s.path("c.ply")); }, {s.path("c.ply"), "line 10", "2 of 3 vertex"});
  write_text(s.path("d.ply"), "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                              "property float z\nend_header\n0 0 0\n1 1\n");
  expect_error([&] { read_cloud(s.path("d.ply")); }, {"line 9", "2 values", "declares 3"});
}

TEST(BadFiles, NaNPosition) {
  Scratch s;
  write_text(s.path("n.ply"), "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                              "property float z\nend_header\n0 0 0\n1 nan 1\n");
  expect_error([&] { read_cloud(s.path("n.ply")); }, {"line 9", "NaN"});
  PointCloud c = full_cloud(5);
  c.positions[3].y() = std::nan("");
  write_cloud(s.path("n2.ply"), c);
  expect_error([&] { read_cloud(s.path("n2.ply")); }, {"byte", "vertex 3", "NaN"});
  write_text(s.path("n.xyz"), "1 2 3\nnan 2 3\n");
  expect_error([&] { read_cloud(s.path("n.xyz")); }, {"line 2", "NaN"});
}

TEST(BadFiles, ValueOutsideItsType) {
  Scratch s;
  write_text(s.path("v.ply"), "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                              "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
                              "end_header\n0 0 0 300 0 0\n");
  expect_error([&] { read_cloud(s.path("v.ply")); }, {"line 11", "red", "does not fit type uchar"});
}

TEST(BadFiles, PlyHeaderProblems) {
  Scratch s;
  write_text(s.path("a.ply"), "plyx\n");
  expect_error([&] { read_cloud(s.path("a.ply")); }, {"line 1", "not a PLY"});
  write_text(s.path("b.ply"), "ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n");
  expect_error([&] { read_cloud(s.path("b.ply")); }, {"line 4", "unknown property type 'float128'"});
  write_text(s.path("c.ply"), "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n");
  expect_error([&] { read_cloud(s.path("c.ply")); }, {"header", "end_header"});
  write_text(s.path("d.ply"), "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n");
  expect_error([&] { read_cloud(s.path("d.ply")); }, {"no vertex property 'z'"});
}

TEST(BadFiles, FaceIndexOutOfRange) {
  Scratch s;
  write_text(s.path("f.off"), "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
  expect_error([&] { read_mesh(s.path("f.off")); }, {"line 6", "vertex index 3"});
  write_text(s.path("g.off"), "OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  expect_error([&] { read_mesh(s.path("g.off")); }, {"line 7", "file ends before all faces"});
}

TEST(BadFiles, PcdProblems) {
  Scratch s;
  const std::string head = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n";
  write_text(s.path("a.pcd"), head + "DATA binary_compressed\n");
  expect_error([&] { read_cloud(s.path("a.pcd")); }, {"byte", "binary_compressed body has no size words"});
  write_text(s.path("b.pcd"), head + "DATA binary\n" + std::string(20, '\0'));
  expect_error([&] { read_cloud(s.path("b.pcd")); }, {"byte", "truncated binary body"});
  write_text(s.path("c.pcd"), head + "DATA ascii\n1 2 3\n");
  expect_error([&] { read_cloud(s.path("c.pcd")); }, {"line 11", "1 of 2 points"});
  write_text(s.path("d.pcd"), "VERSION 0.7\nFIELDS x y z\nSIZE 4 4\n");
  expect_error([&] { read_cloud(s.path("d.pcd")); }, {"line 3", "SIZE has 2 entries for 3 fields"});
  write_text(s.path("e.pcd"), "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 3\nDATA ascii\n");
  expect_error([&] { read_cloud(s.path("e.pcd")); }, {"POINTS 3 differs"});
}

TEST(AtomicWrite, FailedWriteLeavesTheOldFileAndNoTemporary) {
  Scratch s;
  const std::string p = s.path("keep.ply");
  write_cloud(p, full_cloud(10));
  const std::string before = read_text(p);
  PointCloud bad = full_cloud(10);
  bad.extras[0].values.pop_back();  // inconsistent: the writer must refuse
  expect_error([&] { write_cloud(p, bad); }, {"label", "9 entries for 10 points"});
  EXPECT_EQ(read_text(p), before);
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(s.dir())) {
    (void)e;
    ++files;
  }
  EXPECT_EQ(files, 1u);
}

TEST(AtomicWrite, UnwritableFolderIsAClearError) {
  expect_error([] { write_cloud("/nonexistent-dir/x.ply", full_cloud(3)); }, {"/nonexistent-dir/x.ply", "cannot open for writing"});
}

// keep_selected drops the other points in place, every attribute with them, and leaves
// the same cloud as select; indices out of order or range are refused.
TEST(PointCloudSelect, InPlaceKeepsTheSameCloudAsSelect) {
  const PointCloud c = full_cloud(300);
  std::vector<std::uint32_t> idx;
  for (std::uint32_t i = 0; i < 300; i += 1 + i % 3) idx.push_back(i);
  PointCloud in_place = c;
  keep_selected(in_place, idx);
  EXPECT_EQ(in_place.size(), idx.size());
  expect_same_cloud(select(c, idx), in_place);
  PointCloud again = c;
  keep_selected(again, std::vector<std::uint32_t>{});
  EXPECT_TRUE(again.empty());
  PointCloud bad = c;
  expect_error([&] { keep_selected(bad, std::vector<std::uint32_t>{3, 2}); }, {"indices", "ascending", "index 1 is 2"});
  expect_error([&] { keep_selected(bad, std::vector<std::uint32_t>{300}); }, {"indices", "under 300"});
}

// The allocator policy takes: after keep_freed_memory, a 16 MB block comes from the heap
// (glibc counts no new mapped block) and stays there when freed. (It was once a no-op:
// its test for glibc ran before any C library header was included.)
TEST(Memory, FreedBlocksStayInTheHeap) {
#if defined(__GLIBC__) && defined(M_MMAP_THRESHOLD)
  keep_freed_memory();
  const auto mapped = [] { return mallinfo2().hblks; };
  const std::size_t before = mapped();
  {
    std::vector<double> block(2'000'000, 1.0);
    EXPECT_EQ(mapped(), before) << "a 16 MB block was mapped instead of taken from the heap";
  }
  EXPECT_EQ(mapped(), before);
#else
  GTEST_SKIP() << "not glibc: the policy is a no-op";
#endif
}
