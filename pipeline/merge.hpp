#pragma once
// Merge and reduce: views brought into one frame (registration/), fused into one cloud
// that keeps each point's view id, and simplified with the k-means method. The paper
// (section 1.3) notes that the method takes several registered point sets at once: its
// clusters are spatial, so the redundancy of overlapping views is what they remove, and an
// overlap comes out no denser than a single view at the same curvature.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/progress.hpp"
#include "core/recording.hpp"
#include "registration/coarse.hpp"
#include "registration/multiview.hpp"
#include "simplify/simplify.hpp"

namespace scanpipe {

struct MergeOptions {
  bool register_views = true;     // false: the poses as given are final
  bool without_prior = false;     // true: the poses given are ignored; features place the views (coarse_priors)
  CoarseOptions coarse;
  std::size_t coarse_reach = 2;   // each view matched with this many next ones (capture order)
  MultiviewOptions registration;
  double normal_tolerance = 0.3;  // NT of the simplification (radians)
  double ratio = 0.1;             // kept share of the merged points ...
  std::size_t target = 0;         // ... or this many (when > 0) ...
  double space_interval = 0;      // ... or this DT (when > 0)
  // Fusion: the kept points projected onto the mean surface of every view's points around
  // them (bilateral, simplify/denoise.hpp), widths from the views' point spacing. false:
  // the kept points are the views' own, untouched (the simplification's subset).
  bool fuse_kept = true;
  // Low-quality measurements: a merged point whose decoder quality (fringe modulation over
  // noise) is below min_quality is left out where a point at or above it lies within about
  // quality_cover view spacings (the same grid cube of that side or one of the 26 around
  // it): the surface there is measured better, by another view or the same one. Where no
  // better point is near, the low-quality points are the only measurement and stay, so the
  // merge keeps its coverage. 0: every point stays; views without quality keep theirs.
  // The registration uses every point. docs/registration.md has the figures.
  double min_quality = 10;
  double quality_cover = 4;
};

// The merge's steps after registration, wall time each: the views moved into one cloud,
// the low-quality points left out (with the largest view's point spacing, which their
// cover and the fusion both use), the simplification, and the kept points' fusion (with
// its grid over the merge).
struct MergeSeconds {
  double transform = 0, low_quality = 0, simplify = 0, fuse = 0;
};

struct MergeResult {
  PointCloud merged;            // every view's points in the world frame (but those left_out), view ids set
  PointCloud reduced;           // the simplified merge (fused: fuse_kept)
  std::vector<std::uint32_t> kept;  // which of the merged points it keeps
  MultiviewResult registration; // poses (given or refined) and the pairs' reports
  CoarsePriors coarse;          // without_prior: the feature-placed priors and their pairs
  SimplifyStats simplify;
  double space_interval = 0;
  MergeSeconds seconds;         // each step's wall time
  PointCloud left_out;          // the merged points left out for low quality (positions, view ids)
};

// `views` in their own frames (normals estimated toward the camera origin where missing);
// `poses` world_from_view per view. Throws Error naming the view or pair that fails.
MergeResult merge_views(std::vector<PointCloud> views, const std::vector<Eigen::Isometry3d>& poses, const MergeOptions& options,
                        const Progress& progress = {});

// The same from views already registered (a scan's IncrementalRegistration): fused at
// the registration's poses and reduced. Views in their own frames, with normals.
MergeResult merge_registered(const std::vector<PointCloud>& views, MultiviewResult registration, const MergeOptions& options,
                             const Progress& progress = {});

// A recording's views as clouds (decoded, triangulated, normals from the pixel grid) and
// their world_from_view from the manifest's poses (the turntable's, or the simulator's).
void recording_views(const std::string& dir, std::vector<PointCloud>& views, std::vector<Eigen::Isometry3d>& poses, const Progress& progress = {});

// A recording's priors from a calibrated turntable axis and each view's recorded angle
// (turntable_world_from_view): for a rig whose recording carries no poses of its own.
std::vector<Eigen::Isometry3d> turntable_priors(const std::string& recording, const TurntableAxis& axis);

// poses.yaml: `views: [{id: N, world_from_view: [16 numbers, row-major]}, ...]` with each
// view's uncertainty when registered. Errors name the file, the view and the key.
void write_poses(const std::string& path, const MultiviewResult& r);
std::vector<Eigen::Isometry3d> read_poses(const std::string& path, std::size_t expected_views);

// The registration's part of a report: its seconds (in all, the pairs' ICP, the joint
// refinement), the joint problem's refreshes and whether it converged, every candidate
// pair's numbers, and each pose's uncertainty.
nlohmann::json registration_report(const MultiviewResult& r);
// For a command's summary line: what the user must know of a registration that stopped
// short (its joint refinement at the cap, not converged), or nothing.
std::string registration_caveat(const MultiviewResult& r);

// The merge's step times, for a report.
nlohmann::json merge_seconds_report(const MergeSeconds& s);

}  // namespace scanpipe
