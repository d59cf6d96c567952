#include "core/io.hpp"

#include <algorithm>
#include <filesystem>

#include <fmt/format.h>

#include "core/error.hpp"

namespace scanpipe {

FileFormat format_from_path(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (ext == ".ply") return FileFormat::Ply;
  if (ext == ".pcd") return FileFormat::Pcd;
  if (ext == ".xyz") return FileFormat::Xyz;
  if (ext == ".xyzn") return FileFormat::Xyzn;
  if (ext == ".xyzrgb") return FileFormat::Xyzrgb;
  if (ext == ".off") return FileFormat::Off;
  throw Error(path, "", fmt::format("unknown file format '{}' (expected .ply, .pcd, .xyz, .xyzn, .xyzrgb or .off)", ext));
}

PointCloud read_cloud(const std::string& path) {
  switch (format_from_path(path)) {
    case FileFormat::Ply: return read_ply(path).vertices;
    case FileFormat::Pcd: return read_pcd(path);
    case FileFormat::Xyz: return read_xyz(path);
    case FileFormat::Xyzn: return read_xyz(path, XyzLayout::Normals);
    case FileFormat::Xyzrgb: return read_xyz(path, XyzLayout::Colors);
    case FileFormat::Off: return read_off(path).vertices;
  }
  return {};
}

Mesh read_mesh(const std::string& path) {
  Mesh m;
  switch (format_from_path(path)) {
    case FileFormat::Ply: m = read_ply(path); break;
    case FileFormat::Off: m = read_off(path); break;
    default: throw Error(path, "", "this format holds no faces; a mesh must be .ply or .off");
  }
  if (m.triangles.empty()) throw Error(path, "", "the file holds no faces");
  return m;
}

void write_cloud(const std::string& path, const PointCloud& cloud, const WriteOptions& options) {
  switch (format_from_path(path)) {
    case FileFormat::Ply: write_ply(path, cloud, {}, options); break;
    case FileFormat::Pcd: write_pcd(path, cloud, options); break;
    case FileFormat::Xyz: write_xyz(path, cloud); break;
    case FileFormat::Xyzn: write_xyz(path, cloud, XyzLayout::Normals); break;
    case FileFormat::Xyzrgb: write_xyz(path, cloud, XyzLayout::Colors); break;
    case FileFormat::Off: write_off(path, cloud); break;
  }
}

void write_mesh(const std::string& path, const Mesh& mesh, const WriteOptions& options) {
  switch (format_from_path(path)) {
    case FileFormat::Ply: write_ply(path, mesh.vertices, mesh.triangles, options); break;
    case FileFormat::Off: write_off(path, mesh.vertices, mesh.triangles); break;
    default: throw Error(path, "", "this format holds no faces; write a mesh as .ply or .off");
  }
}

}  // namespace scanpipe
