#pragma once
// Multi-view registration: every view of a part into one frame. From a prior pose per view
// (a turntable's axis and angles, a robot, or identity), each pair of views whose measured
// overlap is enough is aligned by pairwise ICP and checked (overlap, residual, agreement
// with the prior); the accepted pairs then refine all poses jointly as one Ceres problem,
// one view held fixed, so that no single pair decides a pose and a bad pair cannot pull
// the set. A view that no accepted pair connects is a failure that names its pairs and
// why, never a silently wrong merge. See docs/registration.md.
#include <Eigen/Geometry>
#include <memory>
#include <string>
#include <vector>

#include "core/point_cloud.hpp"
#include "core/progress.hpp"
#include "registration/registration.hpp"

namespace scanpipe {

struct MultiviewOptions {
  IcpOptions pairwise;                // levels empty: default_levels of the part's diagonal
  double min_overlap = 0.25;          // a pair needs this share of the smaller view's samples paired
  // Candidates: only each view's largest prior overlaps, up to this share of the other
  // views (rounded up; 1: every pair). On a turntable, a half is the views within a quarter
  // turn either way; on the bench's sets it was more accurate than every pair, in less time
  // (docs/registration.md has the figures, and the one set where it was less accurate).
  double candidate_share = 0.5;
  std::size_t max_pairs_per_view = 0; // when not 0: this many per view instead of the share
  double max_prior_rotation_deg = 10; // a pair's correction beyond this disagrees with the priors
  double max_prior_translation = 0.05;  // ... or beyond this share of the diagonal
  double max_rms = 0.004;             // a pair's point-to-plane rms beyond this share of the diagonal is not trusted
  // At most this many correspondence refreshes of the joint problem, ending sooner when no
  // view moves more than global_convergence (radians + diagonals). The bench's sets converge
  // in 6-12 on average; a pinion (a toothed shaft, never tuned on) crept along a direction
  // its views hold weakly for 33 on average, and stopped at 10 its translations were 4.6
  // times farther from the truth (docs/registration.md, "Refreshes until converged").
  // MultiviewResult::joint_converged says which it was.
  int global_iterations = 60;
  double global_convergence = 1e-5;
  std::size_t global_acceleration = 3;  // Anderson acceleration of the refreshes: this many past steps (0: none)
  bool symmetric = true;              // joint residuals: symmetric (both normals), or point to plane
  std::size_t global_samples = 6000;  // per view and direction of each pair
  double global_distance = 0.004;     // pairs within this share of the diagonal in the joint problem,
  double global_reach_rms = 6;        // ... or within this many times the median pair's rms, if farther
  // Once the refreshes have converged, one last refresh and solve with this many samples
  // per view and direction (0 or at most global_samples: none). The converged poses only
  // need polishing, and with noisy views their error is mostly the noise the samples
  // happen to carry: more samples at the end average it down (docs/registration.md).
  std::size_t final_samples = 20000;
  int final_refreshes = 3;            // ... at most this many refreshes (one left it short of converged)
  // ... and its residual, with `symmetric`: the source's normal weighted by this, 1 the
  // symmetric residual of the refreshes before, 0 point to plane. At 0.75 the translations
  // came out nearer the truth on 13 of 15 sets (five meshes, two never tuned on), the
  // rotations at most 0.0005 degrees worse (docs/registration.md, "The final pass's residual").
  double final_symmetry = 0.75;
  // The joint problem's pairs next to a crease: where a sample's nearest target point lies
  // on the other face (its normal more than this many degrees from the sample's), the pair
  // is the nearest of its 8 nearest whose normal agrees, or none (0: the nearest, whatever
  // its normal). Pairs across a sharp crease keep one sign instead of cancelling and slide
  // views along it: on the default rig's fandisk replay, 20 took the views from 0.0216 mm
  // to 0.0051 mm of their true places and the merge from 0.0161 to 0.0100 mm of the part,
  // but on noisier views (the bench's) the test refuses good pairs as often as bad ones
  // (docs/registration.md, "Pairs that agree across a crease").
  double pair_normal_agreement_deg = 0;
  // IncrementalRegistration::refine_so_far: the views so far refined jointly with this
  // many refreshes while the next view is captured; finish() then starts near its end, the
  // last view's pairs being all that is new, and refreshes until converged (0: none,
  // finish() starts from the pairs' motions alone).
  int warm_refreshes = 3;
  std::size_t warm_samples = 2000;    // ... with this many samples per edge direction (the pace: docs/registration.md)
  std::size_t fixed_view = 0;         // the view whose pose is held
  // Organized views (those that keep their pixel grid) are registered by their points
  // projected onto their 3 x 3 window planes, except where their normals turn by more than
  // this within the window (a crease); the poses apply to the views as given. On a face
  // that takes the noise along the normal down threefold: measured better on most meshes,
  // never tuned on included (docs/registration.md, "Views projected onto their window
  // planes"). 0: the points as they are.
  double window_plane_turn_deg = 10;
  // The final pass leaves out every pair whose target point lies on a crease of its
  // (organized) view: where the view's normals within 3 x 3 pixels turn by more than this
  // from the point's. There the target's normal is neither face's and its point is not on
  // a window plane, and a sample on one face paired with the other keeps one sign instead
  // of cancelling ("What limits the translation"). Measured nearer the truth in translation
  // on 6 of 8 meshes (fandisk 0.0081% to 0.0058% of the diagonal), the same on one, a third
  // farther on one (docs/registration.md, "Pairs to a crease left out of the final pass").
  // 0: every pair kept.
  double final_crease_turn_deg = 20;
  // The poses' uncertainty: the joint problem's residuals grouped by the cell of this share
  // of the diagonal their sample lies in, each cell's gradient one draw (a cluster-robust,
  // "sandwich" covariance). A point's noise enters every residual it is in, to each
  // neighbour and both ways, and a decode errs alike over a patch: counted as independent
  // (0 here: the information J^T J scaled by the residual variance) the 1-sigma measured
  // 2-10 times below the errors (docs/registration.md, "How far the uncertainty holds").
  double uncertainty_cell = 0.02;
  // A set registered at once: only the pairs that place the views (a spanning tree from the
  // held one) are aligned from the priors through every ICP level; the others are checked
  // from where those put their views, at the finest level alone, with the same tests. On
  // the bench's sets at 0.05% noise: the same accepted pairs and the same errors to the
  // fourth decimal, in 0.91-0.94x the time; at 0.2%, where the joint reach follows the
  // median pair's rms, the pinion's same pairs and poses within 0.008 degrees (docs/registration.md,
  // "Pairs checked where the placement puts them"). false: every pair from the priors.
  bool check_from_placement = true;
};

struct PairReport {
  std::size_t source = 0, target = 0;
  double prior_overlap = 0;  // share of the source's samples within reach from the priors
  bool aligned = false;      // pairwise ICP ran
  // ... from where the pairs that placed the views put them, at the finest level
  // (MultiviewOptions::check_from_placement), not from the priors through every level
  bool from_placement = false;
  int icp_iterations = 0;    // over its levels
  bool accepted = false;
  std::string why;           // when not accepted
  double overlap = 0, rms = 0;
  double correction_deg = 0, correction = 0;  // how far ICP moved it from the priors (deg, length)
  double final_rms = 0;      // after the joint refinement
};

struct ViewPose {
  Eigen::Isometry3d world_from_view = Eigen::Isometry3d::Identity();
  // 1-sigma along the worst axis from the joint problem's covariance (MultiviewOptions::uncertainty_cell);
  // the translation is the view's motion at the part's centre
  double rotation_sigma_deg = 0, translation_sigma = 0;
};

struct MultiviewResult {
  std::vector<ViewPose> poses;
  std::vector<PairReport> pairs;  // every candidate pair considered
  double diagonal = 0;
  double seconds = 0;
  double pairwise_seconds = 0, joint_seconds = 0;  // of which: the pairs' ICP, the joint refinement
  double final_seconds = 0;  // of joint_seconds, the final pass over more samples (0: none ran)
  int joint_refreshes = 0;  // correspondence refreshes of the joint refinement
  // Whether the joint refinement converged before the final pass: no view moved more than
  // global_convergence in its last refresh, or the steps stopped shrinking within 10 times
  // that (the noise floor of noisy views); false: it stopped at its cap of refreshes, and
  // the poses may still be creeping along a direction the views hold weakly.
  bool joint_converged = false;
  double incremental_seconds = 0;  // of `seconds`, spent as the views arrived (IncrementalRegistration::add)
};

// `views` are clouds with normals in their own (camera) frames; `priors` their
// world_from_view guesses. Throws Error naming a view that cannot be placed and every
// pair that could have placed it, with the reason each was refused.
MultiviewResult register_views(const std::vector<PointCloud>& views, const std::vector<Eigen::Isometry3d>& priors,
                               const MultiviewOptions& options = {}, const Progress& progress = {});

// The frame a registration refines in: centred on the part, and the scale every reach and
// voxel follows (the largest view's robust diagonal).
struct RegistrationFrame {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double diagonal = 0;
};
// register_views' own: the priors' mean of every point, the largest view's extent.
RegistrationFrame registration_frame(const std::vector<PointCloud>& views, const std::vector<Eigen::Isometry3d>& priors);
// A scan's, from its first view alone (the others are not captured yet).
RegistrationFrame registration_frame(const PointCloud& first_view, const Eigen::Isometry3d& prior);

// Registration as the views arrive (a scan): add() moves a view into the frame, builds its
// pyramid and aligns its pairs with the views before it, while the next view is captured;
// finish() refines every pose jointly, as register_views does. Over the same views, priors
// and frame the result is register_views'. The frame must be known from the start (a scan
// takes it from its first view). Not for use from several threads at once.
class IncrementalRegistration {
 public:
  IncrementalRegistration(const MultiviewOptions& options, const RegistrationFrame& frame);
  ~IncrementalRegistration();
  IncrementalRegistration(const IncrementalRegistration&) = delete;
  IncrementalRegistration& operator=(const IncrementalRegistration&) = delete;
  // Throws Error naming the view when it has no normals or too few points.
  void add(const PointCloud& view, const Eigen::Isometry3d& prior);
  std::size_t views() const;
  // The views so far refined together (warm_refreshes refreshes), so that finish() starts
  // near its end: for the time between two views, not after the last (finish() refines).
  // Does nothing while a view is not connected to the fixed one yet, or with a cap per view.
  void refine_so_far();
  MultiviewResult finish(const Progress& progress = {});
  struct State;

 private:
  std::unique_ptr<State> s_;
};

// Rotation (degrees) and translation of the motion a^-1 b: how far two poses differ.
double rotation_between_deg(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b);
double translation_between(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b);

}  // namespace scanpipe
