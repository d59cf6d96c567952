#pragma once
// Reading and writing point clouds and meshes: PLY (ascii, binary little/big endian),
// PCD v0.7 (ascii, binary), XYZ (x y z [nx ny nz]) and OFF meshes, chosen by extension.
//
// Every reader either returns the whole file or throws Error naming the file, the line or
// byte offset and the problem; it never returns a silently short cloud. Every writer writes
// a temporary file beside the target and renames it into place, so an interrupted export
// never leaves a truncated file under the final name.
#include <span>
#include <string>

#include "core/point_cloud.hpp"

namespace scanpipe {

enum class FileFormat { Ply, Pcd, Xyz, Off };

// By extension (case-insensitive); throws Error for anything else.
FileFormat format_from_path(const std::string& path);

struct WriteOptions {
  bool binary = true;       // PLY and PCD; XYZ and OFF are always text
  bool big_endian = false;  // binary PLY only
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
PointCloud read_xyz(const std::string& path);
void write_xyz(const std::string& path, const PointCloud& cloud);
Mesh read_off(const std::string& path);
void write_off(const std::string& path, const PointCloud& vertices, Triangles triangles = {});

}  // namespace scanpipe
