#pragma once
// Adaptive simplification by k-means clustering: Shi, Liang & Liu, "Adaptive
// simplification of point cloud using k-means clustering", CAD 43 (2011) 910-922.
// docs/simplification.md says how the paper's ambiguous steps are read and what the
// knobs below do.
//
// The output is a true subset: the indices of kept input points (the paper, section 1.3).
// Results are deterministic for a given input and options, whatever the thread count.
#include <cstdint>
#include <numbers>
#include <span>
#include <string>
#include <vector>

#include "core/point_cloud.hpp"
#include "core/progress.hpp"

namespace scanpipe {

enum class InitMode { Marking, Grid };             // section 3.1: radius marking, or the grid variant
enum class BoundaryMode { Paper, Angle, None };    // section 3.2 detector: neighbour count, angle gap, off
enum class RefineMode { Paper, Coverage };         // section 3.4 as written, or keep coverage

// The defaults are the default mode: the options the bench found best (docs/
// simplification.md); paper_options() gives the paper's steps as written. Only the space
// interval has no default (or let simplify_kmeans_to_count find it for a point count).
struct SimplifyOptions {
  double space_interval = 0;     // DT, a length (> 0)
  double normal_tolerance = 0.3; // NT, radians in (0, pi); the paper recommends 0.2-0.4

  InitMode init = InitMode::Grid;  // paper: Marking

  BoundaryMode boundary = BoundaryMode::Angle;   // paper: Paper
  int min_neighbours = 6;                        // paper: fewer than 6 centroids within sqrt(3) DT
  double angle_gap = std::numbers::pi / 2;       // angle detector: largest tangent-plane gap
  double angle_radius_factor = 2.0;              // angle detector looks within this times DT
  double alpha = 7.0 / 6.0;                      // Eq. 13
  bool repeat_boundary_split = false;            // split again while Eq. 13 holds (paper: once)
  int max_boundary_splits = 16;                  // cap for the repeated split

  // 3.3: of the member pairs whose normal deviation is within this (in cosine) of the
  // largest, the closest pair seeds the split (the paper does not say which pair of many
  // equal ones; the closest marks where the normal changes).
  double seed_tie_tolerance = 1e-12;
  // Clusters larger than this find their most deviating pair by repeated farthest-normal
  // sweeps instead of all pairs (O(m) instead of O(m^2)); 0 = always exact. Paper mode
  // keeps the exact test up to 16384 members, far beyond any cluster a sensible DT makes
  // (a target search can try absurd ones on the way).
  std::size_t exact_deviation_limit = 4096;      // paper: 16384

  RefineMode refine = RefineMode::Coverage;      // paper: Paper
  double delta = 1.0 / 3.0;                      // Eqs. 15-16
  // Coverage refinement: a refined cluster's kept leaves lie at least coverage_spacing DT
  // apart. With coverage_grading g > 0, DT (NT / theta)^g apart instead, theta the widest
  // angle between its leaves' normals, within [coverage_spacing, 1] DT: on sampled meshes
  // g = 0.5 (floor 0.4) lowered the errors by 2-5%, on a scan's merge (noisy normals) it
  // put the cloud farther from the part (docs/simplification.md), so it is off.
  double coverage_spacing = 0.5;
  double coverage_grading = 0;
  // Refine initial clusters subdivided at least this deep; shallower ones keep every leaf
  // (a cluster split once across a sharp edge keeps a point on each face). Paper: 3
  // (depth > 2, section 3.4).
  int refine_min_depth = 2;

  // Target search only (simplify_kmeans_to_count): a run that keeps at least
  // (1 - count_fill) times the target is brought up to it by farthest-member insertion,
  // and one that keeps up to (1 + count_fill / 3) times it down by removing one of the
  // closest pair of kept points in a cluster, instead of another run at another DT. 0 =
  // DT alone decides the count (paper: 0).
  double count_fill = 0.2;
};

// Paper mode: every step exactly as the paper and the spec describe it.
SimplifyOptions paper_options(double space_interval, double normal_tolerance);
// The default mode (SimplifyOptions{}) with DT and NT set.
SimplifyOptions default_options(double space_interval, double normal_tolerance);

// Throws Error naming the option when a parameter is out of its domain.
void validate(const SimplifyOptions& options);

// The paper's Table 1 counts and Table 2 timings of one run.
struct SimplifyStats {
  std::size_t input_points = 0;
  std::size_t initial_centroids = 0;
  std::size_t boundary_clusters = 0;     // detected
  std::size_t boundary_splits = 0;       // Eq. 13 fired (once per new cluster)
  std::size_t clusters = 0;              // after the boundary step
  std::size_t leaves = 0;                // after recursive subdivision
  std::size_t refined_clusters = 0;      // initial clusters of depth >= refine_min_depth
  std::size_t kept = 0;                  // after refinement (and the count fill)
  std::size_t filled = 0;                // added by the target search's count fill
  std::size_t trimmed = 0;               // removed by it (a run a little over the target)
  int max_depth = 0;
  double seconds_initialization = 0;     // Table 2 columns
  double seconds_boundary = 0;
  double seconds_subdivision = 0;
  double seconds_refinement = 0;
  double seconds_total() const {
    return seconds_initialization + seconds_boundary + seconds_subdivision + seconds_refinement;
  }
};

// What each step decided, for tests, pictures and reports (cheap to fill).
struct SimplifyDiagnostics {
  std::vector<std::uint32_t> initial_centroids;  // input indices, one per initial cluster
  std::vector<std::uint8_t> boundary;            // per initial cluster: detected as boundary
  std::vector<int> depth;                        // per initial cluster: deepest leaf
  std::vector<std::uint32_t> cluster_of_kept;    // per kept point: its initial cluster
};

struct SimplifyResult {
  std::vector<std::uint32_t> kept;  // ascending input indices
  SimplifyStats stats;
  SimplifyDiagnostics diagnostics;
};

// Needs unit normals oriented consistently: throws Error when a normal is not unit length,
// or when over 5% of the points checked (2,000, spread over the cloud) have a
// normal facing away from most of their nearest neighbours' (unoriented normals, as from
// a plain PCA, flip about half of them).
SimplifyResult simplify_kmeans(const PointCloud& cloud, const SimplifyOptions& options, const Progress& progress = {});

// One run at options.space_interval, then the target search's count fill up to `count`
// points: each added point is the member farthest from the kept points of its own
// initial cluster, from the cluster whose farthest member is farthest (ties: the cluster
// whose centroid comes first in the input, then the member first in position order, x
// then y then z); stats.filled says how many were. A run that keeps more than `count`
// loses the surplus instead: each removed point is one of the closest pair of kept points
// within an initial cluster (the closest pair first; of the two, the later in the input),
// and no cluster loses its last point, so fewer may go; stats.trimmed says how many did.
SimplifyResult simplify_kmeans_filled(const PointCloud& cloud, const SimplifyOptions& options, std::size_t count,
                                      const Progress& progress = {});

// Section 3.2's split test (Eqs. 11-13) for the members `part` of a boundary cluster
// whose centroid is `centre`, with `neighbours` the centroids within sqrt(3) DT: D_C is
// the centre's mean distance to them (Eq. 11), D_M a member's (Eq. 12 takes the largest);
// returns the member with the largest D_M when MaxD_M > alpha D_C (Eq. 13), the new
// cluster's seed, else UINT32_MAX (no split).
std::uint32_t boundary_split_member(std::span<const Eigen::Vector3d> points, const Eigen::Vector3d& centre,
                                    std::span<const std::uint32_t> part, std::span<const Eigen::Vector3d> neighbours,
                                    double alpha);

// Target-count mode: searches DT so the result has `target` points within `tolerance`
// (relative); NT and every other option stay as given. With options.count_fill > 0 the
// search accepts a run that keeps a little less (down to 1 - count_fill times the target)
// and adds the missing points, each the member farthest from its cluster's kept points,
// or a little more (up to 1 + count_fill / 3 times) and removes the surplus, each one of
// the closest pair in a cluster: exactly `target` points, from one full run instead of
// two or three, most of the time. Throws Error when the target
// cannot be reached (more than the input, or not within the search's range).
struct TargetSearch {
  double space_interval = 0;
  int evaluations = 0;
};
SimplifyResult simplify_kmeans_to_count(const PointCloud& cloud, SimplifyOptions options, std::size_t target,
                                        double tolerance = 0.01, TargetSearch* search = nullptr,
                                        const Progress& progress = {});

}  // namespace scanpipe
