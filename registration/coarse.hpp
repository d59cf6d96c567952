#pragma once
// Coarse alignment with no prior: two views of a part in unknown relative poses. Each view
// is reduced to one point per voxel and described by Fast Point Feature Histograms (FPFH,
// Rusu, Blodow & Beetz 2009: the angles between a point's normal and its neighbours',
// binned); each descriptor's nearest in the other view, both ways, gives candidate
// correspondences, from which RANSAC draws triples whose edge lengths agree, fits a rigid
// motion to each and keeps the one most correspondences agree with. The result is then
// checked: enough inliers, a large enough share of the matches, and a measured overlap of
// the moved clouds, and no rival motion far from it nearly as good (a symmetric part
// matches itself several ways); a pair that fails says which check and by how much. See
// docs/registration.md.
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/kdtree.hpp"
#include "core/point_cloud.hpp"
#include "core/progress.hpp"

namespace scanpipe {

using Fpfh = std::array<float, 33>;  // three 11-bin histograms (alpha, phi, theta), each summing to 100

struct CoarseOptions {
  double voxel = 0.02;            // share of the view's diagonal: the reduced clouds' voxel
  double feature_radius = 5;      // FPFH neighbourhood, in voxels
  double inlier_distance = 1.5;   // a correspondence agrees with a motion within this many voxels
  double edge_similarity = 0.9;   // a RANSAC triple's edges agree in length to this ratio
  int iterations = 100000;        // RANSAC triples drawn
  bool mutual = false;            // matches: each the other's nearest descriptor (false, measured better: either's)
  std::size_t min_inliers = 15;
  double min_inlier_ratio = 0.025; // of the matches
  double min_overlap = 0.3;       // share of the source's voxels within inlier_distance of the target, moved
  bool camera_frames = true;      // views in their cameras' frames (z forward): coarse_priors checks free space
  double free_space_tolerance = 3;  // voxels in front of the seen surface that count as free space
  double max_free_space = 0.1;    // refused when more of the moved points lie in the other camera's free space
  double max_rival = 0.7;         // ambiguous when a motion over 25 degrees away has this share of the best's inliers
  bool resolve_rivals = true;     // match_neighbours: an ambiguous pair's motions each refined by ICP and checked
                                  // (overlap, rms, free space); placed when exactly one passes (false: refused)
  std::uint64_t seed = 1;
};

// Every point's FPFH over the neighbours within `radius` (the cloud needs normals).
std::vector<Fpfh> fpfh_features(const PointCloud& cloud, double radius);

// A view reduced and described once, for matching against several others.
struct FeatureCloud {
  PointCloud points;  // voxel-reduced, with normals
  std::vector<Fpfh> features;
  std::unique_ptr<KdTree> tree;
  double voxel = 0;
};
FeatureCloud describe(const PointCloud& cloud, double voxel, const CoarseOptions& options = {});

struct CoarseResult {
  Eigen::Isometry3d target_from_source = Eigen::Isometry3d::Identity();
  std::size_t matches = 0;   // mutual nearest descriptors
  std::size_t inliers = 0;   // matches the motion maps within inlier_distance
  double inlier_ratio = 0, overlap = 0;
  std::string why;           // empty when every check passed
  // Ambiguous (why says so): the distinct motions over 25 degrees from the best (and from
  // each other) with at least max_rival of its inliers, most inliers first.
  std::vector<Eigen::Isometry3d> rivals;
  bool accepted() const { return why.empty(); }
};

// RANSAC over the mutual matches of two described views; the checks fill `why`.
CoarseResult match_views(const FeatureCloud& source, const FeatureCloud& target, const CoarseOptions& options = {});

// The same from two clouds with normals: voxel = options.voxel times the larger diagonal.
CoarseResult align_without_prior(const PointCloud& source, const PointCloud& target, const CoarseOptions& options = {});

// Free space: the share of either view's points that `target_from_source` puts clearly
// (over `tolerance` voxels) in front of what the other view's camera saw where it saw
// something; both clouds in their own cameras' frames (z forward), range images of cells
// of one voxel at the median depth. A right motion puts almost none there; a part matched
// onto itself the wrong way round puts many (its surfaces land between the other camera
// and what that camera saw).
double free_space(const PointCloud& source, const PointCloud& target, const Eigen::Isometry3d& target_from_source, double voxel,
                  double tolerance = 3);

// Priors for register_views when there are none: views in capture order (a turntable, a
// robot's path, a part turned by hand), each matched with the next `reach` views (the
// last wrapping to the first: a full turn closes the loop), the accepted matches refined by
// pairwise ICP and checked for free space, then chained from view 0 through accepted
// neighbouring pairs (the largest overlap first); every other accepted pair must agree
// with the chain, or the chain is refused.
struct CoarsePairReport {
  std::size_t source = 0, target = 0;
  CoarseResult coarse;
  Eigen::Isometry3d target_from_source = Eigen::Isometry3d::Identity();  // refined by ICP
  double icp_overlap = 0, icp_rms = 0;
  double free_space = 0;  // share of points ICP's motion puts in front of what the other camera saw (camera_frames)
  std::size_t motions_tried = 1;  // the best and, when the features were ambiguous, its rivals (resolve_rivals)
  // Refused as ambiguous after ICP: the distinct refined motions that passed every check
  // (chain_pairs may still place the pair by the loop of a full turn).
  struct Passed {
    Eigen::Isometry3d target_from_source;
    double icp_overlap = 0, icp_rms = 0, free_space = 0;
  };
  std::vector<Passed> passed_motions;
  bool accepted = false;
  std::string why;
};
struct CoarsePriors {
  std::vector<Eigen::Isometry3d> world_from_view;  // view 0's frame is the world's
  std::vector<CoarsePairReport> pairs;
  double seconds = 0;
};
// The two steps: every pair matched and refined (reported, never thrown), then chained
// (throws Error naming a view no accepted pair reaches, with each of its pairs' reasons,
// or a pair that disagrees with the chain of the others; when the neighbouring pairs
// close the loop of a full turn, a farther pair that disagrees with them is marked
// refused instead, with the reason).
std::vector<CoarsePairReport> match_neighbours(const std::vector<PointCloud>& views, const CoarseOptions& options = {}, std::size_t reach = 2,
                                               const Progress& progress = {});
std::vector<Eigen::Isometry3d> chain_pairs(std::vector<CoarsePairReport>& pairs, std::size_t views);
CoarsePriors coarse_priors(const std::vector<PointCloud>& views, const CoarseOptions& options = {}, std::size_t reach = 2,
                           const Progress& progress = {});

}  // namespace scanpipe
