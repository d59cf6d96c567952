#pragma once
// Reading and writing point clouds and meshes: PLY (ascii, binary little/big endian),
// PCD v0.7 (ascii, binary, binary_compressed), XYZ (x y z [nx ny nz]) with Open3D's
// .xyzn and .xyzrgb, and OFF meshes (with NOFF, COFF and CNOFF), chosen by extension.
//
// Every reader either returns the whole file or throws Error naming the file, the line or
// byte offset and the problem; it never returns a silently short or padded cloud, and it
// allocates only what the file's size can justify (a header that declares 1e10 points is
// refused before any allocation). Every writer writes
// a temporary file beside the target and renames it into place, so an interrupted export
// never leaves a truncated file under the final name.
#include <span>
#include <string_view>
#include <string>
#include <vector>

#include "core/point_cloud.hpp"

namespace scanpipe {

enum class FileFormat { Ply, Pcd, Xyz, Xyzn, Xyzrgb, Off };

// By extension (case-insensitive); throws Error for anything else.
FileFormat format_from_path(const std::string& path);

struct WriteOptions {
  bool binary = true;       // PLY and PCD; XYZ and OFF are always text
  bool big_endian = false;  // binary PLY only
  // Header comment lines (PLY "comment", PCD "#"): what made the file, with its parameters.
  // A line break in one becomes a space.
  std::vector<std::string> comments;
};

PointCloud read_cloud(const std::string& path);  // OFF: its vertices
Mesh read_mesh(const std::string& path);         // PLY with faces, or OFF
void write_cloud(const std::string& path, const PointCloud& cloud, const WriteOptions& options = {});
void write_mesh(const std::string& path, const Mesh& mesh, const WriteOptions& options = {});

// The individual formats, for callers that know what they hold.
Mesh read_ply(const std::string& path);  // faces empty for a plain cloud
using Triangles = std::span<const std::array<std::uint32_t, 3>>;
void write_ply(const std::string& path, const PointCloud& vertices, Triangles triangles = {},
               const WriteOptions& options = {});
PointCloud read_pcd(const std::string& path);
void write_pcd(const std::string& path, const PointCloud& cloud, const WriteOptions& options = {});
// XYZ layouts: .xyz is x y z or x y z nx ny nz (told by the first point); .xyzn always
// has normals; .xyzrgb has colours as three numbers in 0..1 (Open3D's convention).
enum class XyzLayout { Auto, Normals, Colors };
PointCloud read_xyz(const std::string& path, XyzLayout layout = XyzLayout::Auto);
void write_xyz(const std::string& path, const PointCloud& cloud, XyzLayout layout = XyzLayout::Auto);
Mesh read_off(const std::string& path);
void write_off(const std::string& path, const PointCloud& vertices, Triangles triangles = {});

// The same readers over bytes in memory (a fuzzer's input, a buffer from elsewhere);
// `name` stands for the file in error messages.
Mesh parse_ply(std::string_view bytes, const std::string& name);
PointCloud parse_pcd(std::string_view bytes, const std::string& name);
PointCloud parse_xyz(std::string_view bytes, const std::string& name, XyzLayout layout = XyzLayout::Auto);
Mesh parse_off(std::string_view bytes, const std::string& name);

}  // namespace scanpipe
