#include "registration/multiview.hpp"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <deque>
#include <limits>
#include <memory>
#include <numeric>
#include <numbers>
#include <optional>
#include <unordered_map>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/kdtree.hpp"
#include "core/ray_bins.hpp"
#include "core/normals.hpp"
#include "core/stopwatch.hpp"
#include "registration/pair_form.hpp"

namespace scanpipe {

double rotation_between_deg(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd((a.inverse() * b).linear()).angle() * 180 / std::numbers::pi;
}
double translation_between(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) { return (a.inverse() * b).translation().norm(); }

namespace {

using Pose6 = std::array<double, 6>;  // angle-axis, translation: a correction in the centred world frame

Eigen::Isometry3d isometry(const Pose6& x) {
  Eigen::Matrix3d R;
  ceres::AngleAxisToRotationMatrix(x.data(), ceres::ColumnMajorAdapter3x3(R.data()));
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = Eigen::Vector3d(x[3], x[4], x[5]);
  return T;
}

Pose6 pose6(const Eigen::Isometry3d& T) {
  const Eigen::AngleAxisd aa(T.linear());
  const Eigen::Vector3d w = aa.angle() * aa.axis();
  return {w.x(), w.y(), w.z(), T.translation().x(), T.translation().y(), T.translation().z()};
}

// A view in the centred world frame of the priors: prior * p - centre.
struct View {
  IcpPyramid pyramid;  // for pairwise ICP, built once for all the view's pairs
  bool full_in_pyramid = true;  // the pyramid's last level is the full cloud; otherwise:
  PointCloud own_full;          // ... the full cloud, its tree and its ray bins
  LazyKdTree own_full_tree;
  RayBins own_full_bins;
  PointCloud own_coarse;  // for the overlap test, unless a pyramid level is it
  std::unique_ptr<KdTree> own_coarse_tree;
  std::size_t coarse_level = 0;
  bool coarse_in_pyramid = false;
  // Per point of full(): on a crease of the view (MultiviewOptions::final_crease_turn_deg),
  // empty when not told.
  std::vector<char> on_crease;
  const PointCloud& full() const { return full_in_pyramid ? pyramid.clouds.back() : own_full; }
  // full()'s tree, and its points binned by their camera rays (organized views; empty
  // otherwise): the joint refinement's searches, exact and about half the tree's cost. With
  // the bins, the tree is built only if they cannot answer a search.
  const LazyKdTree& full_tree() const { return full_in_pyramid ? pyramid.trees.back() : own_full_tree; }
  const RayBins& full_bins() const { return full_in_pyramid ? pyramid.finest_bins : own_full_bins; }
  const PointCloud& coarse() const { return coarse_in_pyramid ? pyramid.clouds[coarse_level] : own_coarse; }
  const KdTree& coarse_tree() const { return coarse_in_pyramid ? pyramid.trees[coarse_level].tree() : *own_coarse_tree; }
};

struct Pair {
  std::uint32_t target = 0;  // the point of view j
  double weight = 0;         // 0: no pair this refresh
};

// Samples of view i paired in view j. Indices, not copies: tens of edges of thousands of
// samples are written once each, and fresh pages cost more here than the arithmetic.
struct Edge {
  std::size_t i = 0, j = 0;
  std::size_t stride = 1;    // sample k is point k * stride of view i
  std::vector<Pair> pairs;   // per sample
  std::vector<TrackedNearest> nearest;  // each sample's last search (empty: not tracked, searched once)
  pair_form::Matrix16 A = pair_form::Matrix16::Zero();  // the pairs' cost as a form (pair_form.hpp),
  pair_form::Matrix16 F = pair_form::Matrix16::Zero();  // ... and its square root, which Ceres reads
};

double overlap_share(const View& a, const View& b, double reach) {
  std::size_t near = 0;
  for (const auto& p : a.coarse().positions) {
    std::uint32_t j;
    double d2;
    if (b.coarse_tree().nearest_within(p, reach, j, d2)) ++near;
  }
  return a.coarse().empty() ? 0 : static_cast<double>(near) / static_cast<double>(a.coarse().size());
}

}  // namespace

// The frame all views are refined in: centred on the part (the priors' mean of every
// point), scaled by the largest view's own extent from the 1st to the 99th percentile on
// each axis (a few stray points must not set it, nor a view whose prior is far off).
RegistrationFrame registration_frame(const std::vector<PointCloud>& views, const std::vector<Eigen::Isometry3d>& priors) {
  RegistrationFrame f;
  std::size_t count = 0;
  for (std::size_t v = 0; v < views.size(); ++v) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (const auto& p : views[v].positions) sum += p;
    f.centre += priors[v].linear() * sum + static_cast<double>(views[v].size()) * priors[v].translation();
    count += views[v].size();
  }
  f.centre /= static_cast<double>(std::max<std::size_t>(count, 1));
  std::vector<double> extent(views.size());
#pragma omp parallel for schedule(dynamic)
  for (std::size_t v = 0; v < views.size(); ++v) extent[v] = robust_diagonal(views[v].positions);
  f.diagonal = extent.empty() ? 0 : *std::max_element(extent.begin(), extent.end());
  return f;
}

RegistrationFrame registration_frame(const PointCloud& view, const Eigen::Isometry3d& prior) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (const auto& p : view.positions) sum += p;
  return {prior * (sum / static_cast<double>(std::max<std::size_t>(view.size(), 1))), robust_diagonal(view.positions)};
}

namespace {

// Whether the joint refinement ends with a final pass over more samples.
bool has_final_pass(const MultiviewOptions& o) { return o.final_samples > o.global_samples; }

// An organized view's positions projected onto its window planes off its creases
// (MultiviewOptions::window_plane_turn_deg), the positions a view is registered by.
std::vector<Eigen::Vector3d> projected_positions(const PointCloud& view, double window_plane_turn_deg) {
  // No crease refits of the planes: the points whose window they would keep to one side
  // are the ones the crease test leaves alone. Two refits measured the same within 0.0004
  // degrees and 0.0006% on 8 meshes, the registration taking 13-20% longer.
  NormalOptions o;
  o.crease_iterations = 0;
  return positions_on_window_planes(view, window_plane_turn_deg, o);
}

// A view moved by its prior into the centred frame, with its ICP pyramid (and the full
// cloud and the coarse one for the overlap test, shared with the pyramid's levels when
// they are the same reduction).
View centred_view(const PointCloud& view, const Eigen::Isometry3d& prior, const Eigen::Vector3d& centre, const std::vector<IcpLevel>& levels,
                  double coarse_voxel, const MultiviewOptions& o) {
  std::vector<Eigen::Vector3d> projected;
  const bool project = o.window_plane_turn_deg > 0 && view.organized();
  if (project) projected = projected_positions(view, o.window_plane_turn_deg);
  const std::vector<Eigen::Vector3d>& positions = project ? projected : view.positions;
  PointCloud c;
  c.positions.reserve(view.size());
  c.normals.reserve(view.size());
  for (std::size_t i = 0; i < view.size(); ++i) {
    c.positions.push_back(prior * positions[i] - centre);
    c.normals.push_back(prior.linear() * view.normals[i]);
  }
  View w;
  if (has_final_pass(o) && o.final_crease_turn_deg > 0 && view.organized()) w.on_crease = crease_points(view, o.final_crease_turn_deg);
  // The view's own positions are in its camera's frame; full() is prior * p - centre.
  RayFrame rays;
  if (view.organized()) rays = {prior.inverse() * Eigen::Translation3d(centre), ray_pitch(view)};
  if (levels.back().voxel != 0) {
    w.full_in_pyramid = false;
    w.own_full = c;
    w.own_full_bins = RayBins(w.own_full.positions, rays.camera_from_points, rays.pitch);
    w.own_full_tree = LazyKdTree(w.own_full.positions);
    if (w.own_full_bins.empty()) w.own_full_tree.tree();
  }
  w.pyramid = icp_pyramid(std::move(c), levels, rays);
  for (std::size_t l = 0; l < levels.size(); ++l)
    if (levels[l].voxel == coarse_voxel) w.coarse_in_pyramid = true, w.coarse_level = l;
  if (!w.coarse_in_pyramid) {
    w.own_coarse = voxel_reduce(w.full(), coarse_voxel);
    w.own_coarse_tree = std::make_unique<KdTree>(w.own_coarse.positions);
  }
  return w;
}

// Which candidates are among each view's `per_view` largest prior overlaps (a pair stays
// when it is among either view's): views seen from all round (a tilted turntable) overlap
// every other, and all to all grows as the square of the views while the far pairs add
// little that the near ones do not already hold (docs/registration.md has the figures).
std::vector<char> best_pairs_per_view(const std::vector<PairReport>& pairs, std::size_t views, std::size_t per_view) {
  std::vector<char> keep(pairs.size(), 0);
  for (std::size_t v = 0; v < views; ++v) {
    std::vector<std::size_t> mine;
    for (std::size_t k = 0; k < pairs.size(); ++k)
      if (pairs[k].source == v || pairs[k].target == v) mine.push_back(k);
    std::stable_sort(mine.begin(), mine.end(), [&](std::size_t a, std::size_t b) { return pairs[a].prior_overlap > pairs[b].prior_overlap; });
    for (std::size_t i = 0; i < std::min(per_view, mine.size()); ++i) keep[mine[i]] = 1;
  }
  return keep;
}

// Pairwise ICP of one candidate pair, judged; returns its motion. From `initial` (the
// identity: the priors), at the pyramid's levels from `first_level` on.
Eigen::Isometry3d align_pair(PairReport& r, const std::vector<View>& views, const MultiviewOptions& o, double diagonal,
                             const Eigen::Isometry3d& initial = Eigen::Isometry3d::Identity(), std::size_t first_level = 0) {
  try {
    IcpOptions io = o.pairwise;
    io.first_level = first_level;
    const IcpResult res = icp_point_to_plane(views[r.source].pyramid, views[r.target].pyramid, io, initial);
    r.aligned = true;
    r.icp_iterations = res.iterations;
    r.overlap = res.overlap;
    r.rms = res.rms;
    r.correction_deg = Eigen::AngleAxisd(res.target_from_source.linear()).angle() * 180 / std::numbers::pi;
    r.correction = res.target_from_source.translation().norm();
    if (r.overlap < o.min_overlap) r.why = fmt::format("overlap {:.2f} after ICP is under {:.2f}", r.overlap, o.min_overlap);
    else if (r.rms > o.max_rms * diagonal) r.why = fmt::format("rms {:.3g} is over {:.3g}", r.rms, o.max_rms * diagonal);
    else if (r.correction_deg > o.max_prior_rotation_deg)
      r.why = fmt::format("ICP turned it {:.2f} deg from the priors (at most {:g})", r.correction_deg, o.max_prior_rotation_deg);
    else if (r.correction > o.max_prior_translation * diagonal)
      r.why = fmt::format("ICP moved it {:.3g} from the priors (at most {:.3g})", r.correction, o.max_prior_translation * diagonal);
    r.accepted = r.why.empty();
    return res.target_from_source;
  } catch (const Error& e) {
    r.why = "ICP failed: " + e.problem();
  }
  return Eigen::Isometry3d::Identity();
}

// Initial corrections along a spanning tree of accepted pairs from the fixed view; a view
// it does not reach is an error that says why each of its pairs was refused.
// With `warm` (corrections of the first views, already refined together), those views
// keep theirs and the tree grows from all of them.
std::vector<Pose6> spanning_tree(const std::vector<PairReport>& pairs, const std::vector<Eigen::Isometry3d>& pair_motion, std::size_t n,
                                 std::size_t fixed, const std::vector<Pose6>& warm = {}) {
  std::vector<Eigen::Isometry3d> T(n, Eigen::Isometry3d::Identity());
  std::vector<bool> placed(n, false);
  placed[fixed] = true;
  std::deque<std::size_t> queue{fixed};
  for (std::size_t v = 0; v < std::min(warm.size(), n); ++v) {
    T[v] = isometry(warm[v]);
    if (!placed[v]) placed[v] = true, queue.push_back(v);
  }
  while (!queue.empty()) {
    const std::size_t v = queue.front();
    queue.pop_front();
    for (std::size_t k = 0; k < pairs.size(); ++k) {
      const PairReport& p = pairs[k];
      if (!p.accepted) continue;
      // pair_motion maps the source's (corrected) frame into the target's: T_s = T_t M.
      if (p.target == v && !placed[p.source]) {
        T[p.source] = T[v] * pair_motion[k];
        placed[p.source] = true;
        queue.push_back(p.source);
      } else if (p.source == v && !placed[p.target]) {
        T[p.target] = T[v] * pair_motion[k].inverse();
        placed[p.target] = true;
        queue.push_back(p.target);
      }
    }
  }
  for (std::size_t v = 0; v < n; ++v) {
    if (placed[v]) continue;
    std::string why;
    for (const auto& p : pairs)
      if (p.source == v || p.target == v)
        why += fmt::format("; pair ({}, {}): {}", p.source, p.target, p.accepted ? "accepted (but not connected to the fixed view)" : p.why);
    throw Error("", fmt::format("view {}", v), fmt::format("cannot be placed{}", why.empty() ? ": no other view overlaps it from the priors" : why));
  }
  std::vector<Pose6> x(n);
  for (std::size_t v = 0; v < n; ++v) x[v] = pose6(T[v]);
  return x;
}

// The nearest pair of every sample within reach, its Tukey weight, then the edge's form
// (one edge on one thread: the edges are refreshed in parallel). The samples' searches are
// tracked (kdtree.hpp): as the poses converge, most samples have not moved far enough to
// change their nearest point, and are not searched again.
constexpr double search_bound = 1.5;  // times the reach: searches made, then skipped, measured 1.25-2 alike

// MultiviewOptions::pair_normal_agreement_deg: of the target points nearest q, the nearest
// whose normal is within the agreement of n (cosine at least min_cos), among this many.
constexpr std::size_t agreeing_candidates = 8;
bool agreeing_nearest(const View& target, const Eigen::Vector3d& q, const Eigen::Vector3d& n, double reach, double min_cos, std::uint32_t& index) {
  std::array<std::uint32_t, agreeing_candidates> near;
  std::array<double, agreeing_candidates> d2;
  const std::size_t found = target.full_tree().tree().knn_within(q, agreeing_candidates, reach, near.data(), d2.data());
  for (std::size_t a = 0; a < found; ++a)
    if (n.dot(target.full().normals[near[a]]) >= min_cos) {
      index = near[a];
      return true;
    }
  return false;
}

// An untracked sample's search (a final pass of one refresh: searched once, no state kept):
// the nearest target point within the reach, asked of the view's ray bins where it has
// them, so that its k-d tree is built only where they cannot answer (as for tracked ones).
bool nearest_once(const View& target, const Eigen::Vector3d& q, double reach, std::uint32_t& index) {
  std::uint32_t found[2];
  double d2[2];
  if (target.full_bins().empty()) return target.full_tree().tree().nearest_within(q, reach, index, d2[0]);
  if (two_nearest_within(target.full_tree(), target.full_bins(), q, reach, found, d2) == 0) return false;
  index = found[0];
  return true;
}

// How a refresh pairs its samples: each with its nearest target point within `reach`,
// weighed by Tukey's loss at half the reach, by the residual of this symmetry; min_cos > -1:
// the pair's normals agree (agreeing_nearest) where the nearest's do not; and whether a
// target on its view's crease pairs at all.
struct Pairing {
  double reach = 0, symmetry = 1, min_cos = -2;
  bool crease_targets = true;
};

double refresh(Edge& e, const std::vector<View>& views, const std::vector<Pose6>& x, const Pairing& how) {
  const double reach = how.reach, tukey_c = 0.5 * how.reach, min_cos = how.min_cos;
  const Eigen::Isometry3d Ti = isometry(x[e.i]), Tj = isometry(x[e.j]), Tj_inv = Tj.inverse();
  const Eigen::Matrix3d target_from_source = Tj_inv.linear() * Ti.linear();
  const PointCloud &source = views[e.i].full(), &target = views[e.j].full();
  // Tukey's loss, rho = c^2/6 (1 - (1 - u^2)^3) for u = r/c < 1 and c^2/6 beyond (a sample
  // with no pair counts as beyond): the energy the acceleration below is checked with.
  const double saturated = tukey_c * tukey_c / 6;
  double energy = 0;
  for (std::size_t k = 0; k < e.pairs.size(); ++k) {
    Pair& pr = e.pairs[k];
    pr.weight = 0;
    energy += saturated;
    const Eigen::Vector3d p = Ti * source.positions[k * e.stride];
    const Eigen::Vector3d q = Tj_inv * p;
    bool found = e.nearest.empty() ? nearest_once(views[e.j], q, reach, pr.target)
                                   : nearest_within(views[e.j].full_tree(), views[e.j].full_bins(), q, reach, search_bound * reach, e.nearest[k], pr.target);
    if (found && min_cos > -1) {
      // Mostly the nearest agrees (a face), and its tracked search is the answer; next to a
      // crease it lies on the other face, and the nearest on the sample's own face is sought.
      const Eigen::Vector3d n = target_from_source * source.normals[k * e.stride];
      if (n.dot(target.normals[pr.target]) < min_cos) found = agreeing_nearest(views[e.j], q, n, reach, min_cos, pr.target);
    }
    if (!found) continue;
    if (!how.crease_targets && !views[e.j].on_crease.empty() && views[e.j].on_crease[pr.target]) continue;
    // Tukey's biweight, w = (1 - (r/c)^2)^2 for |r| < c, as the square root on the residual.
    const double res = (Tj.linear() * target.normals[pr.target]).dot(p - Tj * target.positions[pr.target]);
    const double u2 = (res / tukey_c) * (res / tukey_c);
    if (u2 >= 1) continue;
    pr.weight = 1 - u2;
    energy -= saturated * pr.weight * pr.weight * pr.weight;
  }
  e.A = pair_form::sum_of_outer_products(e.pairs.size(), [&](std::size_t k, pair_form::Vector16& a) {
    const Pair& pr = e.pairs[k];
    if (pr.weight == 0) return false;
    a = pair_form::coefficients(source.positions[k * e.stride], source.normals[k * e.stride], target.positions[pr.target],
                                target.normals[pr.target], pr.weight, how.symmetry);
    return true;
  });
  e.F = pair_form::square_root(e.A);
  return energy;
}

double edge_rms(const Edge& e, const std::vector<View>& views, const std::vector<Pose6>& x) {
  const Eigen::Isometry3d Ti = isometry(x[e.i]), Tj = isometry(x[e.j]);
  const PointCloud &source = views[e.i].full(), &target = views[e.j].full();
  double s = 0;
  std::size_t n = 0;
  for (std::size_t k = 0; k < e.pairs.size(); ++k) {
    const Pair& pr = e.pairs[k];
    if (pr.weight == 0) continue;
    const double r = (Tj.linear() * target.normals[pr.target]).dot(Ti * source.positions[k * e.stride] - Tj * target.positions[pr.target]);
    s += r * r;
    ++n;
  }
  return n ? std::sqrt(s / static_cast<double>(n)) : 0;
}

// Where view v's 6 columns start among the free views' (the fixed view has none).
Eigen::Index free_offset(std::size_t v, std::size_t fixed) { return 6 * static_cast<Eigen::Index>(v < fixed ? v : v - 1); }

// The joint problem's information J^T J (each edge's 6+6 columns, dz^T A dz by its form;
// the fixed view left out, so it has full rank).
Eigen::MatrixXd information(const std::vector<Edge>& edges, const std::vector<Pose6>& x, std::size_t fixed) {
  const Eigen::Index n = 6 * static_cast<Eigen::Index>(x.size() - 1);
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n, n);
  for (const Edge& e : edges) {
    pair_form::Vector16 z;
    Eigen::Matrix<double, 16, 12> dz;
    pair_form::motion_features(x[e.i].data(), x[e.j].data(), z, &dz);
    const Eigen::Matrix<double, 12, 12> He = dz.transpose() * e.A * dz;
    const std::array<std::size_t, 2> view{e.i, e.j};
    for (int a = 0; a < 2; ++a)
      for (int b = 0; b < 2; ++b)
        if (view[a] != fixed && view[b] != fixed)
          H.block<6, 6>(free_offset(view[a], fixed), free_offset(view[b], fixed)) += He.block<6, 6>(6 * a, 6 * b);
  }
  return H;
}

// A sample's cell of side `cell` in the centred frame, as one key (21 bits an axis: the
// part spans a few hundred cells at most).
std::int64_t cell_key(const Eigen::Vector3d& p, double cell) {
  const auto axis = [&](double c) { return (static_cast<std::int64_t>(std::floor(c / cell)) + (1 << 20)) & ((1 << 21) - 1); };
  return axis(p.x()) | axis(p.y()) << 21 | axis(p.z()) << 42;
}

// The meat of the sandwich: B = sum over cells c of S_c S_c^T, S_c the gradient of the
// cost's residuals whose sample lies in c (rho a^T dz per residual rho = a.z, summed per
// edge and cell as 16-vectors first, one product by dz per edge and cell).
Eigen::MatrixXd clustered_scores(const std::vector<Edge>& edges, const std::vector<View>& views, const std::vector<Pose6>& x, std::size_t fixed,
                                 double symmetry, double cell) {
  std::vector<std::unordered_map<std::int64_t, pair_form::Vector16>> sums(edges.size());
#pragma omp parallel for schedule(dynamic)
  for (std::size_t k = 0; k < edges.size(); ++k) {
    const Edge& e = edges[k];
    const Eigen::Isometry3d Ti = isometry(x[e.i]);
    pair_form::Vector16 z;
    pair_form::motion_features(x[e.i].data(), x[e.j].data(), z, nullptr);
    const PointCloud &source = views[e.i].full(), &target = views[e.j].full();
    // Samples in scan order mostly share their predecessor's cell: one lookup per run.
    std::int64_t last = -1;
    pair_form::Vector16* sum = nullptr;
    for (std::size_t s = 0; s < e.pairs.size(); ++s) {
      const Pair& pr = e.pairs[s];
      if (pr.weight == 0) continue;
      const Eigen::Vector3d& p = source.positions[s * e.stride];
      const std::int64_t key = cell_key(Ti * p, cell);
      if (key != last) sum = &sums[k].try_emplace(key, pair_form::Vector16::Zero()).first->second, last = key;
      const pair_form::Vector16 a = pair_form::coefficients(p, source.normals[s * e.stride], target.positions[pr.target], target.normals[pr.target], pr.weight, symmetry);
      *sum += a.dot(z) * a;
    }
  }
  const Eigen::Index n = 6 * static_cast<Eigen::Index>(x.size() - 1);
  std::unordered_map<std::int64_t, Eigen::VectorXd> score;
  for (std::size_t k = 0; k < edges.size(); ++k) {
    pair_form::Vector16 z;
    Eigen::Matrix<double, 16, 12> dz;
    pair_form::motion_features(x[edges[k].i].data(), x[edges[k].j].data(), z, &dz);
    for (const auto& [key, sum] : sums[k]) {
      auto [it, fresh] = score.try_emplace(key, Eigen::VectorXd::Zero(n));
      const Eigen::Matrix<double, 12, 1> g = dz.transpose() * sum;
      if (edges[k].i != fixed) it->second.segment<6>(free_offset(edges[k].i, fixed)) += g.head<6>();
      if (edges[k].j != fixed) it->second.segment<6>(free_offset(edges[k].j, fixed)) += g.tail<6>();
    }
  }
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(n, n);
  for (const auto& [key, S] : score) B.selfadjointView<Eigen::Lower>().rankUpdate(S);
  return B.selfadjointView<Eigen::Lower>();
}

// 1-sigma pose uncertainty along each view's worst axis (rotation, and translation at the
// part's centre, the frame's origin). With `cell` > 0 the sandwich H^-1 B H^-1
// (clustered_scores); with 0, H^-1 scaled by the residual variance, as if every residual
// were independent.
void covariances(const std::vector<Edge>& edges, const std::vector<View>& views, const std::vector<Pose6>& x, std::size_t fixed,
                 double residual_variance, double symmetry, double cell, std::vector<ViewPose>& poses) {
  const Eigen::MatrixXd H = information(edges, x, fixed);
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(H);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return;
  const Eigen::MatrixXd H_inv = ldlt.solve(Eigen::MatrixXd::Identity(H.rows(), H.cols()));
  const Eigen::MatrixXd C = cell > 0 ? Eigen::MatrixXd(H_inv * clustered_scores(edges, views, x, fixed, symmetry, cell) * H_inv)
                                      : Eigen::MatrixXd(H_inv * residual_variance);
  for (std::size_t v = 0; v < x.size(); ++v) {
    if (v == fixed) continue;
    const Eigen::Index o = free_offset(v, fixed);
    const Eigen::Matrix3d Cw = C.block<3, 3>(o, o), Ct = C.block<3, 3>(o + 3, o + 3);
    poses[v].rotation_sigma_deg = std::sqrt(std::max(0.0, Cw.selfadjointView<Eigen::Lower>().eigenvalues().maxCoeff())) * 180 / std::numbers::pi;
    poses[v].translation_sigma = std::sqrt(std::max(0.0, Ct.selfadjointView<Eigen::Lower>().eigenvalues().maxCoeff()));
  }
}

// Samples of view i for its edge to view j: an even spread of `samples` points. Those
// outside the overlap find no pair and add nothing; an edge's weight therefore goes with
// its overlap. (Keeping only the samples paired at the start, or spreading a fixed count
// over the overlap, both measured worse on the CAD parts: docs/registration.md.)
// `tracked`: the samples keep their last search, for refreshes to come.
Edge edge_samples(std::size_t size, std::size_t i, std::size_t j, std::size_t samples, bool tracked) {
  Edge e;
  e.i = i;
  e.j = j;
  e.stride = std::max<std::size_t>(1, size / std::max<std::size_t>(1, samples));
  e.pairs.resize((size + e.stride - 1) / e.stride);
  if (tracked) e.nearest.resize(e.pairs.size());
  return e;
}

// Every accepted pair as two edges (both directions), each with `samples` samples.
std::vector<Edge> joint_edges(const std::vector<View>& views, const std::vector<PairReport>& pairs, std::size_t samples,
                              std::vector<std::size_t>& edge_pair, bool tracked = true) {
  std::vector<std::array<std::size_t, 2>> ends;
  edge_pair.clear();
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    if (!pairs[k].accepted) continue;
    ends.push_back({pairs[k].source, pairs[k].target});
    ends.push_back({pairs[k].target, pairs[k].source});
    edge_pair.insert(edge_pair.end(), 2, k);
  }
  std::vector<Edge> edges(ends.size());
#pragma omp parallel for schedule(dynamic)
  for (std::size_t k = 0; k < ends.size(); ++k) edges[k] = edge_samples(views[ends[k][0]].full().size(), ends[k][0], ends[k][1], samples, tracked);
  return edges;
}

// Anderson acceleration of a fixed-point iteration x <- G(x) (here: refresh the pairs,
// solve): the next point is the combination of the last few G(x) whose residuals G(x) - x
// combine to the least (Walker & Ni 2011's type II, as in Pavlov et al.'s AA-ICP, 2018).
// ICP's steps shrink slowly where a part slides on itself (a plate, noisy views); the
// combination takes the longer step they point to. Translations are scaled by the
// diagonal to weigh like the angles. `depth` 0: the plain iteration.
struct Anderson {
  std::size_t depth;
  double diagonal;
  std::deque<Eigen::VectorXd> dF, dG;
  Eigen::VectorXd last_f, last_g;
  bool extrapolated = false;  // the last next() was not the plain step
  Anderson(std::size_t d, double diag) : depth(d), diagonal(diag) {}
  void reset() {
    dF.clear();
    dG.clear();
    last_f.resize(0);
    extrapolated = false;
  }
  Eigen::VectorXd flat(const std::vector<Pose6>& x) const {
    Eigen::VectorXd v(6 * static_cast<Eigen::Index>(x.size()));
    for (std::size_t i = 0; i < x.size(); ++i)
      for (int k = 0; k < 6; ++k) v[6 * static_cast<Eigen::Index>(i) + k] = k < 3 ? x[i][static_cast<std::size_t>(k)] : x[i][static_cast<std::size_t>(k)] / diagonal;
    return v;
  }
  std::vector<Pose6> poses(const Eigen::VectorXd& v) const {
    std::vector<Pose6> x(static_cast<std::size_t>(v.size() / 6));
    for (std::size_t i = 0; i < x.size(); ++i)
      for (int k = 0; k < 6; ++k) x[i][static_cast<std::size_t>(k)] = k < 3 ? v[6 * static_cast<Eigen::Index>(i) + k] : v[6 * static_cast<Eigen::Index>(i) + k] * diagonal;
    return x;
  }
  // From the point `at` the step reached `g`: the next point to refresh at.
  std::vector<Pose6> next(const std::vector<Pose6>& at, const std::vector<Pose6>& g_poses) {
    extrapolated = false;
    if (depth == 0) return g_poses;
    const Eigen::VectorXd g = flat(g_poses), f = g - flat(at);
    if (last_f.size() == f.size()) {
      dF.push_back(f - last_f);
      dG.push_back(g - last_g);
      if (dF.size() > depth) dF.pop_front(), dG.pop_front();
    }
    last_f = f;
    last_g = g;
    if (dF.empty()) return g_poses;
    Eigen::MatrixXd F(f.size(), static_cast<Eigen::Index>(dF.size())), G(f.size(), static_cast<Eigen::Index>(dG.size()));
    for (std::size_t k = 0; k < dF.size(); ++k) F.col(static_cast<Eigen::Index>(k)) = dF[k], G.col(static_cast<Eigen::Index>(k)) = dG[k];
    const Eigen::VectorXd gamma = F.colPivHouseholderQr().solve(f);
    if (!gamma.allFinite()) return g_poses;
    extrapolated = true;
    return poses(g - G * gamma);
  }
};

// Whether the joint refreshes have reached the noise floor of noisy views: the last steps
// within 10 times the convergence and none of the last 3 smaller than every one before.
// On views with 0.2% noise the steps stop shrinking at 1-2e-5 as the pairs re-form around
// the noise, and would run to the cap; a creep along a weakly held direction (the pinion's
// 2-7e-4 per refresh) is far above the band and goes on (docs/registration.md, "Refreshes
// until converged").
bool at_noise_floor(const std::vector<double>& steps, double convergence) {
  constexpr std::size_t recent = 3;
  if (steps.size() <= recent || steps.back() >= 10 * convergence) return false;
  const auto split = steps.end() - static_cast<std::ptrdiff_t>(recent);
  return *std::min_element(split, steps.end()) >= *std::min_element(steps.begin(), split);
}

// How a joint refinement ended: its refreshes, and whether the last solve moved no view
// more than the convergence or the steps reached the noise floor (false: the refreshes ran
// out first).
struct Refined {
  int refreshes = 0;
  bool converged = false;
  double final_seconds = 0;  // of the final pass, when one ran
};

// One Ceres problem over every view's correction, the fixed view held; the pairs refreshed
// and the problem solved until no view moves more than the convergence. `cost` is the
// final cost. `symmetry` weighs the source's normal in the residual
// (pair_form::coefficients).
Refined refine_jointly(std::vector<Edge>& edges, const std::vector<View>& views, std::vector<Pose6>& x, const MultiviewOptions& o,
                       const Pairing& how, double diagonal, double& cost, const Progress& progress) {
  ceres::Problem problem;
  for (Edge& e : edges) problem.AddResidualBlock(new pair_form::FormCost(e.F), nullptr, x[e.i].data(), x[e.j].data());
  problem.SetParameterBlockConstant(x[o.fixed_view].data());
  ceres::Solver::Options so;
  // 16 residuals per edge over 6 (n - 1) free parameters: a small dense system.
  so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  so.max_num_iterations = 5;
  so.num_threads = 1;  // a few dozen 16-row blocks: nothing to share
  // Corrections are a few degrees and millimetres about the part's centre: the default
  // stop tests (relative to the parameters' size) are not fooled by 500 mm camera offsets.
  so.function_tolerance = 1e-12;
  so.parameter_tolerance = 1e-12;
  ceres::Solver::Summary summary;
  const auto refresh_all = [&] {
    double energy = 0;
#pragma omp parallel for schedule(dynamic) reduction(+ : energy)
    for (std::size_t k = 0; k < edges.size(); ++k) energy += refresh(edges[k], views, x, how);
    return energy;
  };
  Anderson anderson(o.global_acceleration, diagonal);
  int refreshes = 0;
  bool converged = false;
  double accepted_energy = std::numeric_limits<double>::infinity();
  std::vector<Pose6> plain;  // the last unaccelerated step's result
  std::vector<double> steps;  // how far the views moved at each refresh
  while (refreshes < o.global_iterations) {
    ++refreshes;
    double energy = refresh_all();
    // An accelerated point that does worse than the last accepted one is dropped for the
    // plain step it came from (Zhang, Yao & Deng 2021 guard their Anderson-accelerated ICP
    // the same way).
    if (anderson.extrapolated && energy > accepted_energy && refreshes < o.global_iterations) {
      std::copy(plain.begin(), plain.end(), x.begin());
      anderson.reset();
      ++refreshes;
      energy = refresh_all();
    }
    accepted_energy = energy;
    const std::vector<Pose6> before = x;
    ceres::Solve(so, &problem, &summary);
    // Most sets converge in 6-12 refreshes on average, a few run to the cap (60): a share
    // of the cap would sit near half for most.
    report(progress, "register", 0.5 + 0.5 * refreshes / (refreshes + 4.0));
    double moved = 0;
    for (std::size_t v = 0; v < x.size(); ++v) {
      double dw = 0, dt = 0;
      for (int k = 0; k < 3; ++k)
        dw += std::pow(x[v][k] - before[v][k], 2), dt += std::pow(x[v][3 + k] - before[v][3 + k], 2);
      moved = std::max(moved, std::sqrt(dw) + std::sqrt(dt) / diagonal);
    }
    // The last refresh's result is final: an extrapolated point is only ever a place to
    // refresh at, never an answer.
    steps.push_back(moved);
    converged = moved < o.global_convergence || at_noise_floor(steps, o.global_convergence);
    if (converged || refreshes >= o.global_iterations) break;
    plain = x;
    const std::vector<Pose6> next = anderson.next(before, x);
    std::copy(next.begin(), next.end(), x.begin());  // in place: Ceres holds pointers into x
  }
  cost = summary.final_cost;
  return {refreshes, converged};
}

// All accepted pairs, both directions, refined together; the fixed view held. Returns the
// refreshes (the final pass's included) and whether those before the final pass converged
// (the final pass only polishes, at most final_refreshes times).
Refined joint_refinement(const std::vector<View>& views, std::vector<PairReport>& pairs, std::vector<Pose6>& x, const MultiviewOptions& o,
                         double diagonal, std::vector<ViewPose>& poses, const Progress& progress) {
  // The reach follows the noise: at least global_distance, and at least global_reach_rms
  // times the median accepted pair's rms, so that on noisy views the Tukey loss (c = half the
  // reach) does not cut into the true residuals' spread and bias the poses.
  std::vector<double> rms;
  for (const auto& p : pairs)
    if (p.accepted) rms.push_back(p.rms);
  std::nth_element(rms.begin(), rms.begin() + static_cast<std::ptrdiff_t>(rms.size() / 2), rms.end());
  const double reach = std::max(o.global_distance * diagonal, rms.empty() ? 0.0 : o.global_reach_rms * rms[rms.size() / 2]);
  std::vector<std::size_t> edge_pair;
  std::vector<Edge> edges = joint_edges(views, pairs, o.global_samples, edge_pair);
  double cost = 0;
  Pairing how;  // the last refinement's, for the uncertainty
  how.reach = reach;
  how.symmetry = o.symmetric ? 1.0 : 0.0;
  how.min_cos = o.pair_normal_agreement_deg > 0 ? std::cos(o.pair_normal_agreement_deg * std::numbers::pi / 180) : -2;
  Refined refined = refine_jointly(edges, views, x, o, how, diagonal, cost, progress);
  if (has_final_pass(o)) {
    const auto t0 = SteadyClock::now();
    // The final pass: new samples, so plain (nothing to extrapolate from), at most
    // final_refreshes refreshes. With one refresh the samples are searched once and not
    // tracked: the nearest within the reach (nearest_once), no state kept (fresh pages
    // cost more than the searches then).
    MultiviewOptions last = o;
    last.global_iterations = o.final_refreshes;
    last.global_acceleration = 0;
    edges = joint_edges(views, pairs, o.final_samples, edge_pair, o.final_refreshes > 1);
    how.symmetry = o.symmetric ? o.final_symmetry : 0.0;
    how.crease_targets = o.final_crease_turn_deg == 0;
    refined.refreshes += refine_jointly(edges, views, x, last, how, diagonal, cost, progress).refreshes;
    refined.final_seconds = seconds_since(t0);
  }
  std::vector<double> rms_of_edge(edges.size());
  std::size_t active = 0;
#pragma omp parallel for schedule(dynamic) reduction(+ : active)
  for (std::size_t k = 0; k < edges.size(); ++k) {
    rms_of_edge[k] = edge_rms(edges[k], views, x);
    for (const auto& pr : edges[k].pairs) active += pr.weight > 0;
  }
  for (std::size_t k = 0; k < edges.size(); ++k) pairs[edge_pair[k]].final_rms = std::max(pairs[edge_pair[k]].final_rms, rms_of_edge[k]);
  const double variance = active > 6 * x.size() ? 2 * cost / static_cast<double>(active - 6 * (x.size() - 1)) : 0;
  covariances(edges, views, x, o.fixed_view, variance, how.symmetry, o.uncertainty_cell * diagonal, poses);
  return refined;
}

}  // namespace

// What a registration holds between its views' arrival and its end: the views in the
// centred frame, the candidate pairs found so far and the motions of those aligned.
struct IncrementalRegistration::State {
  MultiviewOptions o;
  RegistrationFrame frame;
  std::vector<IcpLevel> levels;
  double coarse_voxel = 0;
  std::vector<View> views;
  std::vector<Eigen::Isometry3d> priors;
  std::vector<PairReport> pairs;
  std::vector<Eigen::Isometry3d> motion;
  std::vector<char> aligned;
  std::vector<Pose6> warm;   // the corrections of the views so far, refined as they came (warm_up)
  double setup_seconds = 0;  // before finish(): the views set up (and, as they came, their pairs aligned)
  bool incremental = false;  // the views came one by one (add)

  State(const MultiviewOptions& options, const RegistrationFrame& f)
      : o(options), frame(f), levels(o.pairwise.levels.empty() ? default_levels(f.diagonal) : o.pairwise.levels), coarse_voxel(0.013 * f.diagonal) {
    // Before any view is set up: a bad share is an error, not minutes of work first.
    if (!(o.candidate_share > 0 && o.candidate_share <= 1))
      throw Error("", "candidate_share", fmt::format("{} is not a share in (0, 1]", o.candidate_share));
    if (!(o.final_symmetry >= 0 && o.final_symmetry <= 1))
      throw Error("", "final_symmetry", fmt::format("{} is not a weight in [0, 1]", o.final_symmetry));
    if (!(o.window_plane_turn_deg >= 0 && o.window_plane_turn_deg < 90))
      throw Error("", "window_plane_turn_deg", fmt::format("{} is not an angle from 0 (off) to under 90 degrees", o.window_plane_turn_deg));
    if (!(o.final_crease_turn_deg >= 0 && o.final_crease_turn_deg < 90))
      throw Error("", "final_crease_turn_deg", fmt::format("{} is not an angle from 0 (off) to under 90 degrees", o.final_crease_turn_deg));
    if (!(o.uncertainty_cell >= 0 && o.uncertainty_cell <= 1))
      throw Error("", "uncertainty_cell", fmt::format("{} is not a share of the diagonal in [0, 1] (0: residuals as independent)", o.uncertainty_cell));
    if (!(o.pair_normal_agreement_deg >= 0 && o.pair_normal_agreement_deg <= 90))
      throw Error("", "pair_normal_agreement_deg", fmt::format("{} is not an angle from 0 to 90 degrees (0: off)", o.pair_normal_agreement_deg));
  }

  // Within reach of a prior off by 5 degrees and 2% of the diagonal (the turntable's
  // typical error) at the part's rim: candidates only, ICP and its checks decide.
  double reach() const { return 0.08 * frame.diagonal; }

  // The pair (i, j) with its prior overlap. The smaller view is the source: its share seen
  // by the other is the pair's overlap (a sliver seen whole by a wide view overlaps it
  // fully, however little of the wide one it covers).
  PairReport prior_pair(std::size_t i, std::size_t j) const {
    PairReport r;
    const bool j_smaller = views[j].full().size() <= views[i].full().size();
    r.source = j_smaller ? j : i;
    r.target = j_smaller ? i : j;
    r.prior_overlap = overlap_share(views[r.source], views[r.target], reach());
    return r;
  }

  // Each pair (i, j) of `ends` a candidate when its prior overlap is enough, in that order;
  // the overlaps measured in parallel.
  void consider(const std::vector<std::array<std::size_t, 2>>& ends) {
    std::vector<PairReport> r(ends.size());
#pragma omp parallel for schedule(dynamic)
    for (std::size_t k = 0; k < ends.size(); ++k) r[k] = prior_pair(ends[k][0], ends[k][1]);
    for (const PairReport& p : r) {
      if (p.prior_overlap < o.min_overlap) continue;  // not a pair: distant views converge to plausible wrong answers
      pairs.push_back(p);
      motion.emplace_back(Eigen::Isometry3d::Identity());
      aligned.push_back(0);
    }
  }

  // The pairs not aligned yet, in parallel, each on one thread (its ICP's own loops then
  // run serially).
  void align_pending(const Progress& progress) {
    std::vector<std::size_t> pending;
    for (std::size_t k = 0; k < pairs.size(); ++k)
      if (!aligned[k]) pending.push_back(k);
    std::size_t done = 0;
#pragma omp parallel for schedule(dynamic)
    for (std::size_t q = 0; q < pending.size(); ++q) {
      const std::size_t k = pending[q];
      motion[k] = align_pair(pairs[k], views, o, frame.diagonal);
      aligned[k] = 1;
#pragma omp critical(scanpipe_register_progress)
      report(progress, "register", 0.5 * static_cast<double>(++done) / static_cast<double>(pending.size()));
    }
  }

  using Placement = std::vector<std::optional<Eigen::Isometry3d>>;  // per view: its correction, once placed

  // Per view not placed yet: its pairs to a view of `wave`, the wave's views in order, then the pairs'.
  std::vector<std::vector<std::size_t>> pairs_to(const std::vector<std::size_t>& wave, const Placement& placed) const {
    std::vector<std::vector<std::size_t>> to(views.size());
    for (const std::size_t v : wave)
      for (std::size_t k = 0; k < pairs.size(); ++k) {
        const std::size_t u = pairs[k].source == v ? pairs[k].target : pairs[k].target == v ? pairs[k].source : views.size();
        if (u < views.size() && !placed[u]) to[u].push_back(k);
      }
    return to;
  }

  // The views placed wave by wave from the held one, each by the first pair (in order) to a
  // view of the last wave that ICP from the priors accepts: the spanning tree's pairs,
  // aligned in parallel within a wave. Unplaced views: none of their pairs to a placed view passed.
  Placement place_by_waves() {
    const std::size_t n = views.size();
    Placement placed(n);
    placed[o.fixed_view] = Eigen::Isometry3d::Identity();
    std::vector<std::size_t> wave{o.fixed_view};
    while (!wave.empty()) {
      const std::vector<std::vector<std::size_t>> candidates = pairs_to(wave, placed);
      std::vector<std::size_t> tried(n, 0), position(n, 0);
      for (std::size_t i = 0; i < wave.size(); ++i) position[wave[i]] = i;
      std::vector<std::array<std::size_t, 3>> next;  // the wave's view that placed it, the pair, the view
      for (;;) {
        std::vector<std::size_t> todo;  // each unplaced view's next candidate
        for (std::size_t u = 0; u < n; ++u)
          if (!placed[u] && tried[u] < candidates[u].size()) todo.push_back(candidates[u][tried[u]]);
        if (todo.empty()) break;
        // Never aligned before: each joins a view of this wave to one not placed yet.
#pragma omp parallel for schedule(dynamic)
        for (std::size_t q = 0; q < todo.size(); ++q) motion[todo[q]] = align_pair(pairs[todo[q]], views, o, frame.diagonal), aligned[todo[q]] = 1;
        for (std::size_t u = 0; u < n; ++u) {
          if (placed[u] || tried[u] >= candidates[u].size()) continue;
          const std::size_t k = candidates[u][tried[u]++];
          if (!pairs[k].accepted) continue;
          // motion maps the source's corrected frame into the target's: T_s = T_t M.
          const std::size_t by = pairs[k].source == u ? pairs[k].target : pairs[k].source;
          placed[u] = pairs[k].source == u ? *placed[by] * motion[k] : *placed[by] * motion[k].inverse();
          next.push_back({position[by], k, u});
        }
      }
      // In the order the tree's search (spanning_tree) meets them, so that it finds this tree.
      std::sort(next.begin(), next.end());
      wave.clear();
      for (const auto& e : next) wave.push_back(e[2]);
    }
    return placed;
  }

  // Every pair not aligned yet whose two views are placed, aligned from where the placement
  // puts them at the finest level only: that start lies within its reach, and the pair's
  // checks (overlap, rms, its motion against the priors) are the same as from the priors.
  void check_from_placement(const Placement& placed) {
    std::vector<std::size_t> rest;
    for (std::size_t k = 0; k < pairs.size(); ++k)
      if (!aligned[k] && placed[pairs[k].source] && placed[pairs[k].target]) rest.push_back(k);
#pragma omp parallel for schedule(dynamic)
    for (std::size_t q = 0; q < rest.size(); ++q) {
      const PairReport& p = pairs[rest[q]];
      const Eigen::Isometry3d start = placed[p.target]->inverse() * *placed[p.source];
      motion[rest[q]] = align_pair(pairs[rest[q]], views, o, frame.diagonal, start, levels.size() - 1);
      pairs[rest[q]].from_placement = true;
      aligned[rest[q]] = 1;
    }
  }

  // A scan's idle time between views: the views so far refined together (a few
  // refreshes), so that after the last view the joint refinement starts near its end.
  // A view no accepted pair reaches yet is no error here: a later view may connect it.
  void warm_up() {
    if (o.warm_refreshes == 0 || views.size() < 3 || o.fixed_view >= views.size()) return;
    std::vector<PairReport> p = pairs;  // the refinement writes final_rms: the report's is finish()'s
    MultiviewOptions w = o;
    w.global_iterations = o.warm_refreshes;
    w.global_samples = std::min(o.global_samples, o.warm_samples);
    w.final_samples = 0;
    try {
      std::vector<Pose6> x = spanning_tree(p, motion, views.size(), o.fixed_view, warm);
      std::vector<ViewPose> poses(views.size());
      joint_refinement(views, p, x, w, frame.diagonal, poses, {});
      warm = std::move(x);
    } catch (const Error&) {
    }
  }

  // The pairs in the order of their views (i < j), as a set at once; then only those
  // among each view's largest overlaps (max_pairs_per_view), which needs every view.
  void keep_best_pairs() {
    std::vector<std::size_t> order(pairs.size());
    std::iota(order.begin(), order.end(), std::size_t{0});
    const auto ends = [&](std::size_t k) { return std::minmax(pairs[k].source, pairs[k].target); };
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return ends(a) < ends(b); });
    std::vector<PairReport> p;
    std::vector<Eigen::Isometry3d> m;
    std::vector<char> al;
    for (const std::size_t k : order) p.push_back(pairs[k]), m.push_back(motion[k]), al.push_back(aligned[k]);
    pairs = std::move(p), motion = std::move(m), aligned = std::move(al);
    const std::size_t others = views.size() - 1;
    // At least one pair per view, however small the share.
    const std::size_t per_view = o.max_pairs_per_view ? o.max_pairs_per_view
                                                      : std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(o.candidate_share * static_cast<double>(others) - 1e-9)));
    if (per_view >= others) return;
    // A pair's ICP depends on its two views alone: those aligned as the views came keep
    // their motions, and the set is the one register_views aligns.
    const std::vector<char> keep = best_pairs_per_view(pairs, views.size(), per_view);
    std::size_t n = 0;
    for (std::size_t k = 0; k < pairs.size(); ++k)
      if (keep[k]) pairs[n] = pairs[k], motion[n] = motion[k], aligned[n] = aligned[k], ++n;
    pairs.resize(n), motion.resize(n), aligned.resize(n);
  }

  MultiviewResult finish(const Progress& progress) {
    const auto t0 = SteadyClock::now();
    if (views.size() < 2) throw Error("", "views", fmt::format("{} view(s): registration needs at least two", views.size()));
    if (o.fixed_view >= views.size()) throw Error("", "fixed_view", fmt::format("{} is not a view (there are {})", o.fixed_view, views.size()));
    keep_best_pairs();
    // A set at once (register_views): the spanning tree's pairs first, from the priors, and
    // the others checked from where those place the views. Views that came one by one had
    // their pairs aligned from the priors as they came.
    if (o.check_from_placement && std::none_of(aligned.begin(), aligned.end(), [](char a) { return a != 0; })) {
      check_from_placement(place_by_waves());
      report(progress, "register", 0.5);
    }
    align_pending(progress);  // the pairs of views no accepted pair placed: from the priors, to say why
    MultiviewResult out;
    out.diagonal = frame.diagonal;
    out.pairs = pairs;
    const auto t1 = SteadyClock::now();
    std::vector<Pose6> x = spanning_tree(out.pairs, motion, views.size(), o.fixed_view, warm);
    out.poses.resize(views.size());
    // Refined as they came (refine_so_far) up to the last view, the refinement starts near
    // its end: the last view's pairs are what is new. It still runs until it converges, not
    // for a fixed few refreshes: on the pinion's replay the poses crept for 13, and capped at
    // 3 they stopped short (docs/registration.md, "Refreshes until converged").
    const Refined refined = joint_refinement(views, out.pairs, x, o, frame.diagonal, out.poses, progress);
    out.joint_refreshes = refined.refreshes;
    out.joint_converged = refined.converged;
    out.final_seconds = refined.final_seconds;
    out.joint_seconds = seconds_since(t1);
    Eigen::Isometry3d to_centre = Eigen::Isometry3d::Identity(), from_centre = Eigen::Isometry3d::Identity();
    to_centre.translation() = -frame.centre;
    from_centre.translation() = frame.centre;
    for (std::size_t v = 0; v < views.size(); ++v) out.poses[v].world_from_view = from_centre * isometry(x[v]) * to_centre * priors[v];
    out.pairwise_seconds = setup_seconds + std::chrono::duration<double>(t1 - t0).count();
    out.incremental_seconds = incremental ? setup_seconds : 0;
    out.seconds = setup_seconds + seconds_since(t0);
    return out;
  }
};

namespace {
void check_view(const PointCloud& v, std::size_t index) {
  if (!v.has_normals()) throw Error("", fmt::format("view {}", index), "needs normals");
  if (v.size() < 100) throw Error("", fmt::format("view {}", index), fmt::format("{} points: too few to register", v.size()));
}
}  // namespace

IncrementalRegistration::IncrementalRegistration(const MultiviewOptions& o, const RegistrationFrame& frame)
    : s_(std::make_unique<State>(o, frame)) {
  if (!(frame.diagonal > 0)) throw Error("", "registration frame", "needs a positive diagonal (the part's scale)");
}
IncrementalRegistration::~IncrementalRegistration() = default;
std::size_t IncrementalRegistration::views() const { return s_->views.size(); }

void IncrementalRegistration::add(const PointCloud& view, const Eigen::Isometry3d& prior) {
  const auto t0 = SteadyClock::now();
  const std::size_t k = s_->views.size();
  check_view(view, k);
  s_->views.push_back(centred_view(view, prior, s_->frame.centre, s_->levels, s_->coarse_voxel, s_->o));
  s_->priors.push_back(prior);
  std::vector<std::array<std::size_t, 2>> ends;
  for (std::size_t i = 0; i < k; ++i) ends.push_back({i, k});
  s_->consider(ends);
  // Each view's pairs while the next is captured. With a cap per view, those the cap
  // leaves out at the end (it needs every view's overlaps) were aligned for nothing, but
  // in time the capture left idle.
  s_->align_pending({});
  s_->incremental = true;
  s_->setup_seconds += seconds_since(t0);
}

void IncrementalRegistration::refine_so_far() {
  const auto t0 = SteadyClock::now();
  s_->warm_up();
  s_->setup_seconds += seconds_since(t0);
}

MultiviewResult IncrementalRegistration::finish(const Progress& progress) { return s_->finish(progress); }

MultiviewResult register_views(const std::vector<PointCloud>& input, const std::vector<Eigen::Isometry3d>& priors, const MultiviewOptions& o,
                               const Progress& progress) {
  const auto t0 = SteadyClock::now();
  if (input.size() < 2) throw Error("", "views", fmt::format("{} view(s): registration needs at least two", input.size()));
  if (priors.size() != input.size()) throw Error("", "priors", fmt::format("{} priors for {} views", priors.size(), input.size()));
  if (o.fixed_view >= input.size()) throw Error("", "fixed_view", fmt::format("{} is not a view (there are {})", o.fixed_view, input.size()));
  for (std::size_t v = 0; v < input.size(); ++v) check_view(input[v], v);
  IncrementalRegistration::State s(o, registration_frame(input, priors));
  // A set at once: the views set up in parallel, then every pair at once.
  s.views.resize(input.size());
#pragma omp parallel for schedule(dynamic)
  for (std::size_t v = 0; v < input.size(); ++v) s.views[v] = centred_view(input[v], priors[v], s.frame.centre, s.levels, s.coarse_voxel, o);
  s.priors = priors;
  std::vector<std::array<std::size_t, 2>> ends;
  for (std::size_t i = 0; i < input.size(); ++i)
    for (std::size_t j = i + 1; j < input.size(); ++j) ends.push_back({i, j});
  s.consider(ends);
  s.setup_seconds = seconds_since(t0);
  return s.finish(progress);
}

}  // namespace scanpipe
