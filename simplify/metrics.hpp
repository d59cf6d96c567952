#pragma once
// The paper's error metrics (sections 1.4 and 1.5), reproducibly.
//
// The paper triangulated the simplified set S' in a commercial tool. We triangulate it
// ourselves with local Delaunay umbrellas: for each point p of S', its k nearest
// neighbours in S' are projected onto p's tangent plane, and p's 2D Voronoi cell among
// them is clipped out; each pair of neighbours whose cell edges meet at a cell vertex
// gives the Delaunay triangle (p, q_i, q_j). An open cell side (the cell reaches the
// clipping square) marks a border, and no triangle spans it. The union of all umbrella
// triangles, deduplicated, is the surface.
//
// Delta_max and Delta_avg (Eqs. 1-2): the distance from every original point q to its
// nearest point on that surface (signed by q's normal, N_q . (q_bar - q)).
// sigma (Eq. 3): the sample standard deviation of the surface's edge lengths.
#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/point_cloud.hpp"
#include "core/progress.hpp"

namespace scanpipe {

struct TriangulationOptions {
  std::size_t k = 24;  // neighbours per umbrella: fewer miss Delaunay neighbours of thin triangles (12 left 3% of a random planar set uncovered, 24 none)
};

// Triangles of the local Delaunay umbrellas of `cloud` (needs normals; unoriented is fine).
std::vector<std::array<std::uint32_t, 3>> umbrella_triangulation(const PointCloud& cloud,
                                                                 const TriangulationOptions& options = {});

struct SimplificationError {
  std::size_t original_points = 0;
  std::size_t simplified_points = 0;
  std::size_t triangles = 0;
  double diagonal = 0;             // of the original's bounding box
  double delta_avg = 0;            // Eq. 2, mean |d(q, S')|
  double delta_max = 0;            // Eq. 1, max |d(q, S')|
  double signed_mean = 0;          // mean d(q, S') with the paper's sign
  double edge_mean = 0;            // mean edge length of the triangulation
  double sigma = 0;                // Eq. 3, sample standard deviation of edge lengths
  double hole_share = 0;           // originals farther than 1% of the diagonal
  double relative(double v) const { return diagonal > 0 ? v / diagonal : 0; }
};

// Needs normals on `simplified` (for the tangent planes) and, for the sign, on `original`.
SimplificationError simplification_error(const PointCloud& original, const PointCloud& simplified,
                                         const TriangulationOptions& options = {}, const Progress& progress = {});

// Accuracy against a known surface (the simulator's scene): each point's exact distance to
// the nearest triangle (a bounding-box tree over the triangles, so that meshes of very
// uneven triangles are measured as exactly as even ones), as mean, rms and maximum, and
// as shares of the mesh's bounding-box diagonal.
struct MeshDistance {
  double mean = 0, rms = 0, max = 0;
  double diagonal = 0;
  std::size_t points = 0;
};
MeshDistance distance_to_mesh(const PointCloud& cloud, const Mesh& mesh);

// A mesh's triangle tree built once, for scoring several clouds against it (a run's merge
// and each of its views). The mesh must outlive it.
class MeshIndex {
 public:
  explicit MeshIndex(const Mesh& mesh);  // throws Error for a mesh without triangles
  ~MeshIndex();
  MeshIndex(const MeshIndex&) = delete;
  MeshIndex& operator=(const MeshIndex&) = delete;
  friend MeshDistance distance_to_mesh(const PointCloud& cloud, const MeshIndex& mesh);

 private:
  struct Tree;
  std::unique_ptr<Tree> tree_;
  double diagonal_ = 0;
};
MeshDistance distance_to_mesh(const PointCloud& cloud, const MeshIndex& mesh);

}  // namespace scanpipe
