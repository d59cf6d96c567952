#pragma once
// Denoising before simplification (the paper, section 2: the method takes the largest
// normal deviation in a cluster, so it is sensitive to noise; "denoise first").
#include <cstdint>
#include <memory>
#include <vector>

#include "core/kdtree.hpp"
#include "core/point_cloud.hpp"
#include "core/progress.hpp"

namespace scanpipe {

// Bilateral point filtering (Fleishman, Drori & Cohen-Or 2003, applied to points): each
// point moves along its normal by
//   sum w_c(|p - q|) w_s(<n, q - p>) <n, q - p> / sum w_c w_s
// over neighbours q within 2 sigma_c, with gaussian weights of widths sigma_c (spatial)
// and sigma_s (range, across the surface). Small sigma_s keeps sharp edges.
struct BilateralOptions {
  double sigma_c = 0;  // spatial width (a length, > 0)
  double sigma_s = 0;  // range width (a length, > 0)
  int iterations = 1;
  // Organized scans: the neighbours looked up in a window of the pixel grid instead of a
  // k-d tree. The window spans 2 sigma_c at the smallest pixel footprint (the 5th
  // percentile of neighbouring pixels' distances), and every candidate is still tested
  // against the radius; on the default scan's views it found exactly the tree's
  // neighbours, 3.1x faster (docs/pipeline.md).
  bool use_grid = true;
};
// Filters positions in place (needs normals; all points move from the same snapshot, so
// the result does not depend on the thread count).
void bilateral_filter(PointCloud& cloud, const BilateralOptions& options, const Progress& progress = {});

// The reference of a fusion (bilateral_project), indexed for its searches within `radius`:
// its points and normals grouped by the cubes of a grid of that side, so that a point's
// neighbours within it lie in the 27 cubes around its own. A grid rather than a k-d tree:
// on the default scan's merge (1.37 M points) it is built in 0.075-0.080 s, where the tree
// took 0.33-0.34 s (docs/pipeline.md, "The fusion's grid"). Needs normals; throws Error
// otherwise, or for a radius that is not a positive length.
namespace detail {
struct RadiusGrid;
}
class ProjectionReference {
 public:
  ProjectionReference(const PointCloud& reference, double radius);
  ~ProjectionReference();
  ProjectionReference(ProjectionReference&&) noexcept;
  ProjectionReference& operator=(ProjectionReference&&) noexcept;
  double radius() const;
  std::size_t size() const { return normals_.size(); }

 private:
  friend void bilateral_project(PointCloud&, const ProjectionReference&, const BilateralOptions&, double);
  std::unique_ptr<const detail::RadiusGrid> grid_;
  std::vector<Eigen::Vector3d> normals_;  // in the grid's order
};

// Fusion of registered views: each of `points` (kept points of a merge) moves along its
// normal by the bilateral mean offset of the reference points (every view's, merged)
// within 2 sigma_c whose normals agree with its own (cosine at least min_normal_cos, so
// the far side of a thin wall or the other face of a sharp edge does not pull it). Where
// views overlap, the point then lies on their mean surface instead of on one view's
// noise; a view's outlier among good points is pulled onto them. The reference must be
// indexed for at least 2 sigma_c.
void bilateral_project(PointCloud& points, const ProjectionReference& reference, const BilateralOptions& options, double min_normal_cos);

// The median distance to the nearest neighbour (over up to 2,000 evenly chosen points):
// the scale of the default widths. Throws Error when the cloud has too few points.
double median_spacing(const PointCloud& cloud);
// The default widths: sigma_c twice the median spacing, sigma_s the spacing (a scanner's
// noise is about a spacing; edges sharper than that stay), one iteration.
BilateralOptions default_bilateral(const PointCloud& cloud);

// Statistical outlier removal (as in PCL): a point whose mean distance to its k nearest
// neighbours exceeds the mean of those means by more than std_ratio standard deviations
// is an outlier. Returns the indices of the points kept, ascending.
struct OutlierOptions {
  std::size_t k = 16;
  double std_ratio = 2.0;
};
std::vector<std::uint32_t> statistical_outlier_removal(const PointCloud& cloud, const OutlierOptions& options);

}  // namespace scanpipe
