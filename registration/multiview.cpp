#include "registration/multiview.hpp"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <memory>
#include <numbers>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/kdtree.hpp"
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
  PointCloud cloud;
  PointCloud coarse;  // for the overlap test
  IcpPyramid pyramid; // for pairwise ICP, built once for all the view's pairs
  std::unique_ptr<KdTree> tree, coarse_tree;
};

struct Pair {
  Eigen::Vector3d q = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::Zero();
  double weight = 0;
};

struct Edge {
  std::size_t i, j;                  // samples of view i paired in view j
  std::vector<Eigen::Vector3d> p, np;  // samples and their normals
  std::vector<Pair> pairs;
  pair_form::Matrix16 A = pair_form::Matrix16::Zero();  // the pairs' cost as a form (pair_form.hpp),
  pair_form::Matrix16 F = pair_form::Matrix16::Zero();  // ... and its square root, which Ceres reads
};

double overlap_share(const View& a, const View& b, double reach) {
  std::size_t near = 0;
  for (const auto& p : a.coarse.positions) {
    std::uint32_t j;
    double d2;
    if (b.coarse_tree->knn(p, 1, &j, &d2) && d2 <= reach * reach) ++near;
  }
  return a.coarse.empty() ? 0 : static_cast<double>(near) / static_cast<double>(a.coarse.size());
}

std::vector<View> centred_views(const std::vector<PointCloud>& views, const std::vector<Eigen::Isometry3d>& priors, Eigen::Vector3d& centre,
                                double& diagonal) {
  std::vector<Eigen::Vector3d> all;
  for (std::size_t v = 0; v < views.size(); ++v)
    for (const auto& p : views[v].positions) all.push_back(priors[v] * p);
  centre.setZero();
  for (const auto& w : all) centre += w;
  centre /= static_cast<double>(all.size());
  // The scale of everything (voxels, reaches) is the largest view's own extent, from the
  // 1st to the 99th percentile on each axis: a few stray points must not set it, nor a
  // view whose prior is far off.
  diagonal = 0;
  for (const auto& v : views) diagonal = std::max(diagonal, robust_diagonal(v.positions));
  std::vector<View> out(views.size());
  for (std::size_t v = 0; v < views.size(); ++v) {
    PointCloud& c = out[v].cloud;
    for (std::size_t i = 0; i < views[v].size(); ++i) {
      c.positions.push_back(priors[v] * views[v].positions[i] - centre);
      c.normals.push_back(priors[v].linear() * views[v].normals[i]);
    }
    out[v].coarse = voxel_reduce(c, 0.013 * diagonal);
    out[v].tree = std::make_unique<KdTree>(c.positions);
    out[v].coarse_tree = std::make_unique<KdTree>(out[v].coarse.positions);
  }
  return out;
}

// The candidates among each view's `per_view` largest prior overlaps (a pair stays when
// it is among either view's): views seen from all round (a tilted turntable) overlap
// every other, and all to all grows as the square of the views while the far pairs add
// little that the near ones do not already hold.
std::vector<PairReport> best_pairs_per_view(std::vector<PairReport> pairs, std::size_t views, std::size_t per_view) {
  if (per_view == 0) return pairs;
  std::vector<char> keep(pairs.size(), 0);
  for (std::size_t v = 0; v < views; ++v) {
    std::vector<std::size_t> mine;
    for (std::size_t k = 0; k < pairs.size(); ++k)
      if (pairs[k].source == v || pairs[k].target == v) mine.push_back(k);
    std::stable_sort(mine.begin(), mine.end(), [&](std::size_t a, std::size_t b) { return pairs[a].prior_overlap > pairs[b].prior_overlap; });
    for (std::size_t i = 0; i < std::min(per_view, mine.size()); ++i) keep[mine[i]] = 1;
  }
  std::vector<PairReport> out;
  for (std::size_t k = 0; k < pairs.size(); ++k)
    if (keep[k]) out.push_back(pairs[k]);
  return out;
}

// Pairwise ICP of one candidate pair from the priors, judged; returns its motion.
Eigen::Isometry3d align_pair(PairReport& r, const std::vector<View>& views, const MultiviewOptions& o, double diagonal) {
  try {
    const IcpResult res = icp_point_to_plane(views[r.source].pyramid, views[r.target].pyramid, o.pairwise);
    r.aligned = true;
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
std::vector<Pose6> spanning_tree(const std::vector<PairReport>& pairs, const std::vector<Eigen::Isometry3d>& pair_motion, std::size_t n,
                                 std::size_t fixed) {
  std::vector<Eigen::Isometry3d> T(n, Eigen::Isometry3d::Identity());
  std::vector<bool> placed(n, false);
  placed[fixed] = true;
  std::deque<std::size_t> queue{fixed};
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

// The nearest pair of every sample within reach, its Tukey weight, then the edge's form.
std::size_t refresh(Edge& e, const std::vector<View>& views, const std::vector<Pose6>& x, double reach, double tukey_c, bool symmetric) {
  const Eigen::Isometry3d Ti = isometry(x[e.i]), Tj = isometry(x[e.j]), Tj_inv = Tj.inverse();
  const View& target = views[e.j];
  std::size_t found = 0;
#pragma omp parallel for schedule(static) reduction(+ : found)
  for (std::size_t k = 0; k < e.p.size(); ++k) {
    Pair& pr = e.pairs[k];
    pr.weight = 0;
    const Eigen::Vector3d in_j = Tj_inv * (Ti * e.p[k]);
    std::uint32_t m;
    double d2;
    if (!target.tree->nearest_within(in_j, reach, m, d2)) continue;
    pr.q = target.cloud.positions[m];
    pr.n = target.cloud.normals[m];
    // Tukey's biweight, w = (1 - (r/c)^2)^2 for |r| < c, as the square root on the residual.
    const double res = (Tj.linear() * pr.n).dot(Ti * e.p[k] - Tj * pr.q), u2 = (res / tukey_c) * (res / tukey_c);
    if (u2 >= 1) continue;
    pr.weight = 1 - u2;
    ++found;
  }
  e.A = pair_form::sum_of_outer_products(e.p.size(), [&](std::size_t k, pair_form::Vector16& a) {
    const Pair& pr = e.pairs[k];
    if (pr.weight == 0) return false;
    a = pair_form::coefficients(e.p[k], e.np[k], pr.q, pr.n, pr.weight, symmetric);
    return true;
  });
  e.F = pair_form::square_root(e.A);
  return found;
}

double edge_rms(const Edge& e, const std::vector<Pose6>& x) {
  const Eigen::Isometry3d Ti = isometry(x[e.i]), Tj = isometry(x[e.j]);
  double s = 0;
  std::size_t n = 0;
  for (std::size_t k = 0; k < e.p.size(); ++k) {
    if (e.pairs[k].weight == 0) continue;
    const double r = (Tj.linear() * e.pairs[k].n).dot(Ti * e.p[k] - Tj * e.pairs[k].q);
    s += r * r;
    ++n;
  }
  return n ? std::sqrt(s / static_cast<double>(n)) : 0;
}

// 1-sigma pose uncertainty from the joint problem's information J^T J (each edge's 6+6
// columns, dz^T A dz by its form; the fixed view left out), scaled by the residual variance.
void covariances(const std::vector<Edge>& edges, const std::vector<Pose6>& x, std::size_t fixed, double residual_variance,
                 std::vector<ViewPose>& poses) {
  const auto slot = [&](std::size_t v) { return v < fixed ? v : v - 1; };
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
          H.block<6, 6>(6 * static_cast<Eigen::Index>(slot(view[a])), 6 * static_cast<Eigen::Index>(slot(view[b]))) += He.block<6, 6>(6 * a, 6 * b);
  }
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(H);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return;
  const Eigen::MatrixXd C = ldlt.solve(Eigen::MatrixXd::Identity(n, n)) * residual_variance;
  for (std::size_t v = 0; v < x.size(); ++v) {
    if (v == fixed) continue;
    const Eigen::Index o = 6 * static_cast<Eigen::Index>(slot(v));
    const Eigen::Matrix3d Cw = C.block<3, 3>(o, o), Ct = C.block<3, 3>(o + 3, o + 3);
    poses[v].rotation_sigma_deg = std::sqrt(std::max(0.0, Cw.selfadjointView<Eigen::Lower>().eigenvalues().maxCoeff())) * 180 / std::numbers::pi;
    poses[v].translation_sigma = std::sqrt(std::max(0.0, Ct.selfadjointView<Eigen::Lower>().eigenvalues().maxCoeff()));
  }
}

// Samples of view i for its edge to view j: an even spread of `samples` points. Those
// outside the overlap find no pair and add nothing; an edge's weight therefore goes with
// its overlap. (Keeping only the samples paired at the start, or spreading a fixed count
// over the overlap, both measured worse on the CAD parts: docs/registration.md.)
Edge edge_samples(const PointCloud& c, std::size_t i, std::size_t j, std::size_t samples) {
  Edge e{i, j, {}, {}, {}};
  const std::size_t stride = std::max<std::size_t>(1, c.size() / std::max<std::size_t>(1, samples));
  for (std::size_t s = 0; s < c.size(); s += stride) {
    e.p.push_back(c.positions[s]);
    e.np.push_back(c.normals[s]);
  }
  e.pairs.resize(e.p.size());
  return e;
}

// All accepted pairs, both directions, refined together; the fixed view held.
void joint_refinement(const std::vector<View>& views, std::vector<PairReport>& pairs, std::vector<Pose6>& x, const MultiviewOptions& o,
                      double diagonal, std::vector<ViewPose>& poses, const Progress& progress) {
  // The reach follows the noise: at least global_distance, and at least global_reach_rms
  // times the median accepted pair's rms, so that on noisy views the Tukey loss (c = half the
  // reach) does not cut into the true residuals' spread and bias the poses.
  std::vector<double> rms;
  for (const auto& p : pairs)
    if (p.accepted) rms.push_back(p.rms);
  std::nth_element(rms.begin(), rms.begin() + static_cast<std::ptrdiff_t>(rms.size() / 2), rms.end());
  const double reach = std::max(o.global_distance * diagonal, rms.empty() ? 0.0 : o.global_reach_rms * rms[rms.size() / 2]);
  std::vector<Edge> edges;
  std::vector<std::size_t> edge_pair;
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    if (!pairs[k].accepted) continue;
    for (const auto& [i, j] : {std::pair{pairs[k].source, pairs[k].target}, std::pair{pairs[k].target, pairs[k].source}}) {
      edges.push_back(edge_samples(views[i].cloud, i, j, o.global_samples));
      edge_pair.push_back(k);
    }
  }
  ceres::Problem problem;
  for (Edge& e : edges) problem.AddResidualBlock(new pair_form::FormCost(e.F), nullptr, x[e.i].data(), x[e.j].data());
  problem.SetParameterBlockConstant(x[o.fixed_view].data());
  ceres::Solver::Options so;
  // 16 residuals per edge over 6 (n - 1) free parameters: a small dense system.
  so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  so.max_num_iterations = 5;
  so.num_threads = 2;
  // Corrections are a few degrees and millimetres about the part's centre: the default
  // stop tests (relative to the parameters' size) are not fooled by 500 mm camera offsets.
  so.function_tolerance = 1e-12;
  so.parameter_tolerance = 1e-12;
  ceres::Solver::Summary summary;
  for (int it = 0; it < o.global_iterations; ++it) {
    for (Edge& e : edges) refresh(e, views, x, reach, 0.5 * reach, o.symmetric);
    const std::vector<Pose6> before = x;
    ceres::Solve(so, &problem, &summary);
    report(progress, "register", 0.5 + 0.5 * (it + 1) / o.global_iterations);
    // Stop when no view moved more than the pairwise ICP's convergence step.
    double moved = 0;
    for (std::size_t v = 0; v < x.size(); ++v) {
      double dw = 0, dt = 0;
      for (int k = 0; k < 3; ++k)
        dw += std::pow(x[v][k] - before[v][k], 2), dt += std::pow(x[v][3 + k] - before[v][3 + k], 2);
      moved = std::max(moved, std::sqrt(dw) + std::sqrt(dt) / diagonal);
    }
    if (moved < o.global_convergence) break;
  }
  std::size_t active = 0;
  for (std::size_t k = 0; k < edges.size(); ++k) {
    pairs[edge_pair[k]].final_rms = std::max(pairs[edge_pair[k]].final_rms, edge_rms(edges[k], x));
    for (const auto& pr : edges[k].pairs) active += pr.weight > 0;
  }
  const double variance = active > 6 * x.size() ? 2 * summary.final_cost / static_cast<double>(active - 6 * (x.size() - 1)) : 0;
  covariances(edges, x, o.fixed_view, variance, poses);
}

}  // namespace

MultiviewResult register_views(const std::vector<PointCloud>& input, const std::vector<Eigen::Isometry3d>& priors, const MultiviewOptions& o,
                               const Progress& progress) {
  const auto t0 = std::chrono::steady_clock::now();
  if (input.size() < 2) throw Error("", "views", fmt::format("{} view(s): registration needs at least two", input.size()));
  if (priors.size() != input.size()) throw Error("", "priors", fmt::format("{} priors for {} views", priors.size(), input.size()));
  if (o.fixed_view >= input.size()) throw Error("", "fixed_view", fmt::format("{} is not a view (there are {})", o.fixed_view, input.size()));
  for (std::size_t v = 0; v < input.size(); ++v) {
    if (!input[v].has_normals()) throw Error("", fmt::format("view {}", v), "needs normals");
    if (input[v].size() < 100) throw Error("", fmt::format("view {}", v), fmt::format("{} points: too few to register", input[v].size()));
  }
  MultiviewResult out;
  Eigen::Vector3d centre;
  std::vector<View> views = centred_views(input, priors, centre, out.diagonal);
  const std::vector<IcpLevel> levels = o.pairwise.levels.empty() ? default_levels(out.diagonal) : o.pairwise.levels;
#pragma omp parallel for schedule(dynamic)
  for (std::size_t v = 0; v < views.size(); ++v) views[v].pyramid = icp_pyramid(views[v].cloud, levels);
  // Within reach of a prior off by 5 degrees and 2% of the diagonal (the turntable's
  // typical error) at the part's rim: candidates only, ICP and its checks decide.
  const double reach = 0.08 * out.diagonal;
  std::vector<Eigen::Isometry3d> motion;
  for (std::size_t i = 0; i < views.size(); ++i)
    for (std::size_t j = i + 1; j < views.size(); ++j) {
      // The smaller view is the source: its share seen by the other is the pair's overlap
      // (a sliver seen whole by a wide view overlaps it fully, however little of the wide
      // one it covers).
      PairReport r;
      const bool j_smaller = views[j].cloud.size() <= views[i].cloud.size();
      r.source = j_smaller ? j : i;
      r.target = j_smaller ? i : j;
      r.prior_overlap = overlap_share(views[r.source], views[r.target], reach);
      if (r.prior_overlap < o.min_overlap) continue;  // not a pair: distant views converge to plausible wrong answers
      out.pairs.push_back(r);
    }
  out.pairs = best_pairs_per_view(std::move(out.pairs), views.size(), o.max_pairs_per_view);
  for (std::size_t k = 0; k < out.pairs.size(); ++k) {
    motion.push_back(align_pair(out.pairs[k], views, o, out.diagonal));
    report(progress, "register", 0.5 * static_cast<double>(k + 1) / static_cast<double>(out.pairs.size()));
  }
  const auto t1 = std::chrono::steady_clock::now();
  out.pairwise_seconds = std::chrono::duration<double>(t1 - t0).count();
  std::vector<Pose6> x = spanning_tree(out.pairs, motion, views.size(), o.fixed_view);
  out.poses.resize(views.size());
  joint_refinement(views, out.pairs, x, o, out.diagonal, out.poses, progress);
  out.joint_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  Eigen::Isometry3d to_centre = Eigen::Isometry3d::Identity(), from_centre = Eigen::Isometry3d::Identity();
  to_centre.translation() = -centre;
  from_centre.translation() = centre;
  for (std::size_t v = 0; v < views.size(); ++v) out.poses[v].world_from_view = from_centre * isometry(x[v]) * to_centre * priors[v];
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace scanpipe
