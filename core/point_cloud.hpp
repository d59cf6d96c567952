#pragma once
// PointCloud: a structure of arrays. Positions always; every other attribute is either
// empty or has one entry per point. Attributes nobody here understands ride along in
// `extras` untouched, so a file read and written back keeps them.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace scanpipe {

// Value types of file properties (PLY's char..double, PCD's I/U/F by size).
enum class ScalarType : std::uint8_t { Int8, UInt8, Int16, UInt16, Int32, UInt32, Float32, Float64 };
std::size_t scalar_size(ScalarType t);
const char* ply_type_name(ScalarType t);

// A named per-point scalar carried through untouched. double holds every value of
// every type above exactly, so the round trip is lossless.
struct ScalarField {
  std::string name;
  ScalarType type = ScalarType::Float32;
  std::vector<double> values;
};

// The type a known attribute was stored as in its file, so writing it back is lossless.
struct StorageTypes {
  ScalarType position = ScalarType::Float32;
  ScalarType normal = ScalarType::Float32;
  ScalarType intensity = ScalarType::Float32;
  ScalarType quality = ScalarType::Float32;
};

struct PointCloud {
  std::vector<Eigen::Vector3d> positions;
  std::vector<Eigen::Vector3d> normals;               // unit length, or empty
  std::vector<std::array<std::uint8_t, 3>> colors;    // RGB, or empty
  std::vector<double> intensity;                      // or empty
  std::vector<double> quality;                        // e.g. fringe modulation over noise
  std::vector<Eigen::Vector2i> pixels;                // source pixel (u, v) of organized scans
  std::vector<std::int32_t> view_ids;                 // which view a point came from
  std::vector<ScalarField> extras;

  // Organized scans: the camera image size the pixels refer to (0 when unorganized).
  int width = 0;
  int height = 0;

  StorageTypes storage;

  std::size_t size() const { return positions.size(); }
  bool empty() const { return positions.empty(); }
  bool has_normals() const { return !normals.empty(); }
  bool organized() const { return width > 0 && height > 0 && pixels.size() == size(); }

  const ScalarField* extra(const std::string& name) const;
};

// Throws Error (naming `source`) if an attribute's length differs from the point count.
void check_consistent(const PointCloud& cloud, const std::string& source = "");

// The points at `indices`, in that order, with every attribute carried through.
PointCloud select(const PointCloud& cloud, std::span<const std::uint32_t> indices);
// The same, in place: `indices` ascending (each at most once), the cloud's other points
// dropped. No second copy of the cloud is allocated: the merge's low-quality step, over
// the default scan's 1.37 M points, took 0.044-0.052 s this way against 0.14-0.22 s, of
// which select had taken 0.16 s (docs/pipeline.md). Throws Error for indices out of order
// or out of range.
void keep_selected(PointCloud& cloud, std::span<const std::uint32_t> indices);
// values[indices[k]] for every k, gathered in parallel: positions or normals copied once
// into the order a loop reads them in.
std::vector<Eigen::Vector3d> gathered(std::span<const Eigen::Vector3d> values, std::span<const std::uint32_t> indices);

// Appends b's points to a; both must carry the same attributes.
void append(PointCloud& a, const PointCloud& b);

struct BoundingBox {
  Eigen::Vector3d min = Eigen::Vector3d::Constant(0);
  Eigen::Vector3d max = Eigen::Vector3d::Constant(0);
  double diagonal() const { return (max - min).norm(); }
};
BoundingBox bounding_box(std::span<const Eigen::Vector3d> points);

// The geometric stages square distances in double precision: coordinates beyond 1e150
// would overflow them (and silently drop or merge points). Throws Error naming `source`.
void check_coordinates(std::span<const Eigen::Vector3d> points, const std::string& source = "");

// Cubes of side `side` over `box`, keyed by 21 bits an axis: throws Error naming `what`
// when an axis would need 2^21 cells or more, or `side` is no positive length.
void check_grid_cells(const BoundingBox& box, double side, const std::string& what);
// The integer coordinates of the cube of side `side` that holds `p`, counted from `origin`,
// and such coordinates packed 21 bits an axis (x highest) into one key.
Eigen::Array3i grid_cell(const Eigen::Vector3d& p, const Eigen::Vector3d& origin, double side);
std::uint64_t cell_key(const Eigen::Array3i& cell);
inline std::uint64_t cell_key(const Eigen::Vector3d& p, const Eigen::Vector3d& origin, double side) { return cell_key(grid_cell(p, origin, side)); }

// A triangle mesh: vertices (with their attributes) and faces as vertex indices.
struct Mesh {
  PointCloud vertices;
  std::vector<std::array<std::uint32_t, 3>> triangles;
};

}  // namespace scanpipe
