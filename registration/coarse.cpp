#include "registration/coarse.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <unordered_map>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/random.hpp"
#include "core/stopwatch.hpp"
#include "registration/registration.hpp"

namespace scanpipe {

namespace {

// The point-pair features of p_i and one neighbour in the Darboux frame of whichever of
// the two normals makes the smaller angle with the line between them (Rusu et al. 2009,
// Eq. 1-3), as bins of the three 11-bin histograms.
bool pair_bins(const Eigen::Vector3d& pi, const Eigen::Vector3d& ni, const Eigen::Vector3d& pj, const Eigen::Vector3d& nj,
               std::array<int, 3>& bins) {
  Eigen::Vector3d d = pj - pi;
  const double dist = d.norm();
  if (dist == 0) return false;
  d /= dist;
  Eigen::Vector3d n1 = ni, n2 = nj;
  double f3 = n1.dot(d);
  if (std::acos(std::min(1.0, std::abs(f3))) > std::acos(std::min(1.0, std::abs(n2.dot(d))))) {
    std::swap(n1, n2);
    d = -d;
    f3 = n1.dot(d);
  }
  Eigen::Vector3d v = d.cross(n1);
  if (v.norm() == 0) return false;
  v.normalize();
  const Eigen::Vector3d w = n1.cross(v);
  const double f2 = v.dot(n2), f1 = std::atan2(w.dot(n2), n1.dot(n2));
  const auto bin = [](double x, double lo, double hi) { return std::clamp(static_cast<int>(11 * (x - lo) / (hi - lo)), 0, 10); };
  bins = {bin(f1, -std::numbers::pi, std::numbers::pi), 11 + bin(f2, -1, 1), 22 + bin(f3, -1, 1)};
  return true;
}

void normalize_parts(Fpfh& h) {
  for (int part = 0; part < 3; ++part) {
    float s = 0;
    for (int b = 0; b < 11; ++b) s += h[static_cast<std::size_t>(11 * part + b)];
    if (s > 0)
      for (int b = 0; b < 11; ++b) h[static_cast<std::size_t>(11 * part + b)] *= 100 / s;
  }
}

}  // namespace

std::vector<Fpfh> fpfh_features(const PointCloud& c, double radius) {
  if (!c.has_normals()) throw Error("", "cloud", "FPFH needs normals");
  const KdTree tree(c.positions);
  const auto nb = radius_batch(tree, c.positions, radius);
  const std::size_t n = c.size();
  // Simplified point feature histograms: each point against its own neighbours.
  std::vector<Fpfh> spfh(n, Fpfh{});
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) {
    std::array<int, 3> bins{};
    for (const std::uint32_t j : nb[i])
      if (j != i && pair_bins(c.positions[i], c.normals[i], c.positions[j], c.normals[j], bins))
        for (const int b : bins) spfh[i][static_cast<std::size_t>(b)] += 1;
    normalize_parts(spfh[i]);
  }
  // FPFH: a point's own histogram plus its neighbours', weighted by inverse distance.
  std::vector<Fpfh> out(n, Fpfh{});
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) {
    Fpfh& h = out[i];
    h = spfh[i];
    std::size_t k = 0;
    Fpfh sum{};
    for (const std::uint32_t j : nb[i]) {
      if (j == i) continue;
      const double d = (c.positions[j] - c.positions[i]).norm();
      if (d == 0) continue;
      for (std::size_t b = 0; b < 33; ++b) sum[b] += static_cast<float>(spfh[j][b] / d);
      ++k;
    }
    if (k)
      for (std::size_t b = 0; b < 33; ++b) h[b] += sum[b] / static_cast<float>(k);
    normalize_parts(h);
  }
  return out;
}

FeatureCloud describe(const PointCloud& cloud, double voxel, const CoarseOptions& o) {
  if (!cloud.has_normals()) throw Error("", "cloud", "coarse alignment needs normals");
  if (voxel <= 0) throw Error("", "voxel", fmt::format("{} is not a positive size", voxel));
  FeatureCloud f;
  f.voxel = voxel;
  f.points = voxel_reduce(cloud, voxel);
  f.features = fpfh_features(f.points, o.feature_radius * voxel);
  f.tree = std::make_unique<KdTree>(f.points.positions);
  return f;
}

namespace {

float distance2(const Fpfh& a, const Fpfh& b) {
  float s = 0;
  for (std::size_t k = 0; k < 33; ++k) s += (a[k] - b[k]) * (a[k] - b[k]);
  return s;
}

std::vector<std::uint32_t> nearest_descriptors(const std::vector<Fpfh>& from, const std::vector<Fpfh>& to) {
  std::vector<std::uint32_t> best(from.size(), 0);
#pragma omp parallel for schedule(dynamic, 64)
  for (std::size_t i = 0; i < from.size(); ++i) {
    float bd = std::numeric_limits<float>::max();
    for (std::size_t j = 0; j < to.size(); ++j) {
      const float d = distance2(from[i], to[j]);
      if (d < bd) {
        bd = d;
        best[i] = static_cast<std::uint32_t>(j);
      }
    }
  }
  return best;
}

// Least-squares rigid motion mapping src[k] onto dst[k] (Umeyama, no scaling).
Eigen::Isometry3d fit_rigid(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst) {
  Eigen::Matrix3Xd a(3, src.size()), b(3, dst.size());
  for (std::size_t k = 0; k < src.size(); ++k) {
    a.col(static_cast<Eigen::Index>(k)) = src[k];
    b.col(static_cast<Eigen::Index>(k)) = dst[k];
  }
  return Eigen::Isometry3d(Eigen::umeyama(a, b, false));
}

struct Matches {
  std::vector<Eigen::Vector3d> s, t;
};

std::vector<std::size_t> inliers_of(const Matches& m, const Eigen::Isometry3d& T, double threshold) {
  std::vector<std::size_t> in;
  for (std::size_t k = 0; k < m.s.size(); ++k)
    if ((T * m.s[k] - m.t[k]).squaredNorm() < threshold * threshold) in.push_back(k);
  return in;
}

struct Hypothesis {
  Eigen::Isometry3d motion = Eigen::Isometry3d::Identity();
  std::size_t count = 0;
};

double degrees_apart(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd((a.inverse() * b).linear()).angle() * 180 / std::numbers::pi;
}

// The best few distinct motions seen (a new one within 5 degrees of a kept one competes
// with it, not with the others): a symmetric part shows as two far-apart motions that
// explain the matches about equally well.
void keep(std::vector<Hypothesis>& kept, const Hypothesis& h, std::size_t capacity) {
  for (auto& k : kept)
    if (degrees_apart(k.motion, h.motion) < 5) {
      if (h.count > k.count) k = h;
      return;
    }
  if (kept.size() < capacity) kept.push_back(h);
  else {
    auto worst = std::min_element(kept.begin(), kept.end(), [](const Hypothesis& x, const Hypothesis& y) { return x.count < y.count; });
    if (h.count > worst->count) *worst = h;
  }
}

// Triples whose three edges have the same lengths in both clouds (a rigid motion keeps
// them) are fitted; the motions most matches agree with are kept.
std::vector<Hypothesis> ransac(const Matches& m, const CoarseOptions& o, double threshold, double min_edge) {
  Random rng(o.seed);
  std::vector<Hypothesis> kept;
  const std::size_t n = m.s.size();
  std::vector<Eigen::Vector3d> a(3), b(3);
  for (int it = 0; it < o.iterations; ++it) {
    std::size_t k[3];
    for (auto& x : k) x = static_cast<std::size_t>(rng.uniform() * static_cast<double>(n));
    if (k[0] == k[1] || k[1] == k[2] || k[0] == k[2]) continue;
    bool consistent = true;
    for (int e = 0; e < 3 && consistent; ++e) {
      const double ls = (m.s[k[e]] - m.s[k[(e + 1) % 3]]).norm(), lt = (m.t[k[e]] - m.t[k[(e + 1) % 3]]).norm();
      consistent = std::min(ls, lt) >= o.edge_similarity * std::max(ls, lt) && std::min(ls, lt) > min_edge;
    }
    if (!consistent) continue;
    for (int e = 0; e < 3; ++e) {
      a[static_cast<std::size_t>(e)] = m.s[k[e]];
      b[static_cast<std::size_t>(e)] = m.t[k[e]];
    }
    Hypothesis h{fit_rigid(a, b), 0};
    for (std::size_t q = 0; q < n; ++q) h.count += (h.motion * m.s[q] - m.t[q]).squaredNorm() < threshold * threshold;
    if (h.count >= 3) keep(kept, h, 8);
  }
  return kept;
}

// Refit a motion to all its inliers (twice: the set grows as the fit improves).
Hypothesis refine(const Matches& m, Hypothesis h, double threshold) {
  std::vector<std::size_t> in = inliers_of(m, h.motion, threshold);
  for (int pass = 0; pass < 2 && in.size() >= 3; ++pass) {
    std::vector<Eigen::Vector3d> a, b;
    for (const std::size_t k : in) {
      a.push_back(m.s[k]);
      b.push_back(m.t[k]);
    }
    h.motion = fit_rigid(a, b);
    in = inliers_of(m, h.motion, threshold);
  }
  h.count = in.size();
  return h;
}

double moved_overlap(const FeatureCloud& source, const FeatureCloud& target, const Eigen::Isometry3d& T, double threshold) {
  std::size_t near = 0;
  for (const auto& p : source.points.positions) {
    std::uint32_t j;
    double d2;
    if (target.tree->knn(T * p, 1, &j, &d2) && d2 < threshold * threshold) ++near;
  }
  return source.points.empty() ? 0 : static_cast<double>(near) / static_cast<double>(source.points.size());
}

// A range image of a view from its own camera (cells of the tangent plane x/z, y/z): the
// nearest depth seen in each.
struct RangeImage {
  double cell = 0;
  std::unordered_map<std::int64_t, double> nearest;
  static std::int64_t key(const Eigen::Vector3d& p, double cell) {
    const auto u = static_cast<std::int64_t>(std::floor(p.x() / p.z() / cell)), v = static_cast<std::int64_t>(std::floor(p.y() / p.z() / cell));
    return (u << 32) ^ (v & 0xffffffff);
  }
};

RangeImage range_image(const PointCloud& c, double voxel) {
  std::vector<double> z;
  for (const auto& p : c.positions)
    if (p.z() > 0) z.push_back(p.z());
  RangeImage r;
  if (z.empty()) return r;
  std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2), z.end());
  r.cell = voxel / z[z.size() / 2];
  for (const auto& p : c.positions) {
    if (p.z() <= 0) continue;
    auto [it, added] = r.nearest.try_emplace(RangeImage::key(p, r.cell), p.z());
    if (!added) it->second = std::min(it->second, p.z());
  }
  return r;
}

// The share of `source`'s points, moved into `target`'s camera frame by T and landing
// where the target saw something, that lie clearly in front of what it saw: the target's
// camera would have seen them there. A right motion puts almost none in that free space;
// a part matched onto itself the wrong way round puts many.
double free_space_share(const PointCloud& source, const RangeImage& target, const Eigen::Isometry3d& T, double tolerance) {
  if (target.cell == 0) return 0;
  std::size_t landed = 0, in_front = 0;
  for (const auto& p0 : source.positions) {
    const Eigen::Vector3d p = T * p0;
    if (p.z() <= 0) continue;
    const auto it = target.nearest.find(RangeImage::key(p, target.cell));
    if (it == target.nearest.end()) continue;
    ++landed;
    in_front += p.z() < it->second - tolerance;
  }
  return landed ? static_cast<double>(in_front) / static_cast<double>(landed) : 0;
}

}  // namespace

double free_space(const PointCloud& source, const PointCloud& target, const Eigen::Isometry3d& T, double voxel, double tolerance) {
  // Both ways: each view's points against what the other's camera saw.
  return std::max(free_space_share(source, range_image(target, voxel), T, tolerance * voxel),
                  free_space_share(target, range_image(source, voxel), T.inverse(), tolerance * voxel));
}

CoarseResult match_views(const FeatureCloud& source, const FeatureCloud& target, const CoarseOptions& o) {
  CoarseResult r;
  const auto st = nearest_descriptors(source.features, target.features), ts = nearest_descriptors(target.features, source.features);
  Matches m;
  for (std::size_t i = 0; i < st.size(); ++i)
    if (!o.mutual || ts[st[i]] == i) {
      m.s.push_back(source.points.positions[i]);
      m.t.push_back(target.points.positions[st[i]]);
    }
  if (!o.mutual)
    for (std::size_t j = 0; j < ts.size(); ++j)
      if (st[ts[j]] != j) {  // the mutual ones are in already
        m.s.push_back(source.points.positions[ts[j]]);
        m.t.push_back(target.points.positions[j]);
      }
  r.matches = m.s.size();
  if (r.matches < std::max<std::size_t>(3, o.min_inliers)) {
    r.why = fmt::format("{} feature matches (at least {} needed)", r.matches, std::max<std::size_t>(3, o.min_inliers));
    return r;
  }
  const double threshold = o.inlier_distance * source.voxel;
  std::vector<Hypothesis> kept = ransac(m, o, threshold, 2 * source.voxel);
  for (auto& h : kept) h = refine(m, h, threshold);
  std::sort(kept.begin(), kept.end(), [](const Hypothesis& x, const Hypothesis& y) { return x.count > y.count; });
  const Hypothesis best = kept.empty() ? Hypothesis{} : kept[0];
  const Eigen::Isometry3d T = best.motion;
  // Rivals far from the winner: a part symmetric under some rotation. (Within 25 degrees a
  // rival is the winner's own basin, poorly fitted on a small overlap.)
  Hypothesis rival;
  for (std::size_t k = 1; k < kept.size(); ++k) {
    if (degrees_apart(kept[k].motion, T) <= 25) continue;
    if (kept[k].count > rival.count) rival = kept[k];
    const bool distinct = std::all_of(r.rivals.begin(), r.rivals.end(), [&](const Eigen::Isometry3d& x) { return degrees_apart(x, kept[k].motion) > 25; });
    if (distinct && static_cast<double>(kept[k].count) >= o.max_rival * static_cast<double>(best.count)) r.rivals.push_back(kept[k].motion);
  }
  const std::vector<std::size_t> in = inliers_of(m, T, threshold);
  r.target_from_source = T;
  r.inliers = in.size();
  r.inlier_ratio = static_cast<double>(r.inliers) / static_cast<double>(r.matches);
  r.overlap = moved_overlap(source, target, T, threshold);
  if (r.inliers < o.min_inliers) r.why = fmt::format("{} inliers of {} matches (at least {} needed)", r.inliers, r.matches, o.min_inliers);
  else if (r.inlier_ratio < o.min_inlier_ratio)
    r.why = fmt::format("inlier ratio {:.3f} is under {:.3f}", r.inlier_ratio, o.min_inlier_ratio);
  else if (r.overlap < o.min_overlap) r.why = fmt::format("overlap {:.2f} is under {:.2f}", r.overlap, o.min_overlap);
  else if (static_cast<double>(rival.count) >= o.max_rival * static_cast<double>(r.inliers))
    r.why = fmt::format("ambiguous: a motion {:.0f} deg from the best explains {} matches to its {} (a symmetric part needs a prior)",
                        degrees_apart(rival.motion, T), rival.count, r.inliers);
  if (r.why.empty() || r.why.rfind("ambiguous", 0) != 0) r.rivals.clear();
  return r;
}

CoarseResult align_without_prior(const PointCloud& source, const PointCloud& target, const CoarseOptions& o) {
  if (source.empty() || target.empty()) throw Error("", "clouds", "coarse alignment needs both clouds non-empty");
  const double voxel = o.voxel * std::max(robust_diagonal(source.positions), robust_diagonal(target.positions));
  return match_views(describe(source, voxel, o), describe(target, voxel, o), o);
}

namespace {

// Pairwise ICP from the coarse motion on the full clouds, judged like register_views'
// pairs: the feature match only has to land within ICP's reach.
void refine_pair(CoarsePairReport& r, const std::vector<PointCloud>& views, const std::vector<FeatureCloud>& described, double diagonal,
                 const CoarseOptions& o, const Eigen::Isometry3d& start) {
  try {
    IcpOptions icp;
    icp.levels = default_levels(diagonal);
    const IcpResult res = icp_point_to_plane(views[r.source], views[r.target], icp, start);
    r.icp_overlap = res.overlap;
    r.icp_rms = res.rms;
    r.target_from_source = res.target_from_source;
    if (res.overlap < 0.25) r.why = fmt::format("overlap {:.2f} after ICP is under 0.25", res.overlap);
    else if (res.rms > 0.004 * diagonal) r.why = fmt::format("rms {:.3g} after ICP is over {:.3g}", res.rms, 0.004 * diagonal);
    else if (o.camera_frames) {
      // Free space on the refined motion (the coarse one may be a few degrees off).
      const FeatureCloud &s = described[r.source], &t = described[r.target];
      r.free_space = free_space(s.points, t.points, r.target_from_source, s.voxel, o.free_space_tolerance);
      if (r.free_space > o.max_free_space)
        r.why = fmt::format("{:.0f}% of the points land in front of what the other camera saw (at most {:.0f}%): a part matched onto itself the wrong way",
                            100 * r.free_space, 100 * o.max_free_space);
    }
  } catch (const Error& e) {
    r.why = "ICP failed: " + e.problem();
  }
  r.accepted = r.why.empty();
}

// A pair the features left ambiguous: each motion (the best, then its rivals) refined and
// checked as an accepted one would be. A symmetric part's wrong matches mostly fail after
// ICP (free space, overlap, rms); the pair is placed when exactly one motion passes, and
// refused, naming the motions that passed, when several do.
void resolve_rivals(CoarsePairReport& r, const std::vector<PointCloud>& views, const std::vector<FeatureCloud>& described, double diagonal,
                    const CoarseOptions& o) {
  std::vector<Eigen::Isometry3d> motions{r.coarse.target_from_source};
  motions.insert(motions.end(), r.coarse.rivals.begin(), r.coarse.rivals.end());
  std::vector<CoarsePairReport> passed;  // distinct after ICP: starts that ICP takes to one motion are one answer
  for (const auto& m : motions) {
    CoarsePairReport trial = r;
    trial.why.clear();
    refine_pair(trial, views, described, diagonal, o, m);
    if (!trial.accepted) continue;
    const auto same = std::find_if(passed.begin(), passed.end(), [&](const CoarsePairReport& p) {
      return degrees_apart(p.target_from_source, trial.target_from_source) < 2;
    });
    if (same == passed.end()) passed.push_back(std::move(trial));
    else if (trial.icp_rms < same->icp_rms) *same = std::move(trial);
  }
  if (passed.size() == 1) {
    r = std::move(passed[0]);
  } else {
    for (const auto& p : passed) r.passed_motions.push_back({p.target_from_source, p.icp_overlap, p.icp_rms, p.free_space});
    r.accepted = false;
    r.why = passed.empty() ? "features: " + r.coarse.why + "; no motion passed after ICP"
                           : fmt::format("features: {}; {} of its {} motions pass after ICP, {:.0f} deg apart (rms {:.4g} and {:.4g}, overlap {:.2f} and {:.2f})",
                                         r.coarse.why, passed.size(), motions.size(),
                                         degrees_apart(passed[0].target_from_source, passed[1].target_from_source), passed[0].icp_rms,
                                         passed[1].icp_rms, passed[0].icp_overlap, passed[1].icp_overlap);
  }
  r.motions_tried = motions.size();
}

}  // namespace

namespace {
bool neighbours(const CoarsePairReport& p, std::size_t n) { return (p.source + 1) % n == p.target || (p.target + 1) % n == p.source; }

double disagreement_deg(const CoarsePairReport& p, const std::vector<Eigen::Isometry3d>& world) {
  return degrees_apart(world[p.target].inverse() * world[p.source], p.target_from_source);
}

// Whether the neighbours close the turn: every neighbouring pair of the loop accepted, and
// the ones the tree left out agreeing with it. A wrong neighbouring match on a symmetric
// part turns the loop by the part's symmetry, so a closed loop vouches for all of them.
bool loop_closes(const std::vector<CoarsePairReport>& pairs, const std::vector<bool>& in_tree, const std::vector<Eigen::Isometry3d>& world,
                 std::size_t n) {
  if (n < 3) return false;
  std::size_t accepted = 0;
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    const CoarsePairReport& p = pairs[k];
    if (!p.accepted || !neighbours(p, n)) continue;
    ++accepted;
    if (!in_tree[k] && disagreement_deg(p, world) > 3) return false;
  }
  return accepted == n;
}

// The neighbouring pair that joins views v and v + 1 (mod n), if there is one.
CoarsePairReport* ring_link(std::vector<CoarsePairReport>& pairs, std::size_t v, std::size_t n) {
  for (auto& p : pairs)
    if ((p.source == v && p.target == (v + 1) % n) || (p.target == v && p.source == (v + 1) % n)) return &p;
  return nullptr;
}

// The loop of a full turn with one gap: a run of neighbouring pairs that the features and
// ICP left ambiguous (several motions passed each), every other neighbouring pair
// accepted. The accepted ones place the gap's two ends; of every choice of one passing
// motion per open pair (at most 256 choices), the one whose motions compose to the ends'
// relative pose within 3 degrees closes the loop, and its motions are accepted. None, or
// several: the gap stays refused. Returns whether it closed.
bool close_the_gap(std::vector<CoarsePairReport>& pairs, const std::vector<Eigen::Isometry3d>& world, const std::vector<bool>& placed,
                   std::size_t n) {
  if (n < 3) return false;
  std::vector<std::size_t> open;  // v: the link (v, v + 1) is open
  for (std::size_t v = 0; v < n; ++v) {
    const CoarsePairReport* p = ring_link(pairs, v, n);
    if (!p || (!p->accepted && p->passed_motions.size() < 2)) return false;
    if (!p->accepted) open.push_back(v);
  }
  if (open.empty()) return false;
  // One contiguous run: rotate it to start after an accepted link.
  std::size_t first = open[0];
  for (std::size_t k = 0; k < open.size(); ++k)
    if (std::find(open.begin(), open.end(), (open[k] + n - 1) % n) == open.end()) first = open[k];
  for (std::size_t k = 0; k < open.size(); ++k)
    if (std::find(open.begin(), open.end(), (first + k) % n) == open.end()) return false;
  const std::size_t a = first, b = (first + open.size()) % n;
  if (!placed[a] || !placed[b]) return false;
  const Eigen::Isometry3d b_from_a = world[b].inverse() * world[a];
  std::vector<CoarsePairReport*> links;
  std::size_t choices = 1;
  for (std::size_t k = 0; k < open.size(); ++k) {
    links.push_back(ring_link(pairs, (first + k) % n, n));
    choices *= links.back()->passed_motions.size();
    if (choices > 256) return false;
  }
  // The motion of the k-th link in the choice c, from view first + k to view first + k + 1.
  const auto step = [&](std::size_t k, std::size_t pick) {
    const CoarsePairReport& p = *links[k];
    const Eigen::Isometry3d& m = p.passed_motions[pick].target_from_source;
    return p.source == (first + k) % n ? m : m.inverse();
  };
  std::vector<std::size_t> closing;  // the choices that close the loop, as mixed-radix numbers
  for (std::size_t c = 0; c < choices; ++c) {
    Eigen::Isometry3d composed = Eigen::Isometry3d::Identity();
    for (std::size_t k = 0, rest = c; k < links.size(); ++k) {
      const std::size_t pick = rest % links[k]->passed_motions.size();
      rest /= links[k]->passed_motions.size();
      composed = step(k, pick) * composed;
    }
    if (degrees_apart(b_from_a, composed) <= 3) closing.push_back(c);
  }
  if (closing.size() != 1) return false;
  for (std::size_t k = 0, rest = closing[0]; k < links.size(); ++k) {
    CoarsePairReport& p = *links[k];
    const CoarsePairReport::Passed m = p.passed_motions[rest % p.passed_motions.size()];
    rest /= p.passed_motions.size();
    p.target_from_source = m.target_from_source;
    p.icp_overlap = m.icp_overlap;
    p.icp_rms = m.icp_rms;
    p.free_space = m.free_space;
    p.accepted = true;
    p.why.clear();
  }
  return true;
}

// Every accepted pair the tree did not use must agree with it: a cycle of accepted pairs
// that does not close holds a wrong one, and no single pair says which. When the
// neighbours close the turn, they are vouched for, and a pair farther apart that disagrees
// is the wrong one: it is refused on its own (a symmetric part matches views two stops
// apart the wrong way as readily as the right one).
void check_cycles(std::vector<CoarsePairReport>& pairs, const std::vector<bool>& in_tree, const std::vector<Eigen::Isometry3d>& world,
                  std::size_t n) {
  const bool closed = loop_closes(pairs, in_tree, world, n);
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    CoarsePairReport& p = pairs[k];
    if (!p.accepted || in_tree[k]) continue;
    const double deg = disagreement_deg(p, world);
    if (deg <= 3) continue;
    if (closed && !neighbours(p, n)) {
      p.accepted = false;
      p.why = fmt::format("disagrees by {:.1f} deg with the closed loop of neighbouring pairs: matched the part the wrong way", deg);
      continue;
    }
    throw Error("", fmt::format("pair ({}, {})", p.source, p.target),
                fmt::format("disagrees by {:.1f} deg with the chain of the other accepted pairs: one of them matched the part the wrong way "
                            "(a symmetric part needs a prior)",
                            deg));
  }
}
}  // namespace

namespace {
// A spanning tree from view 0 over the accepted neighbouring pairs (capture order), the
// largest ICP overlap first: each view placed through the best such pair that reaches it.
struct RingTree {
  std::vector<Eigen::Isometry3d> world;
  std::vector<bool> placed, in_tree;
};
RingTree neighbour_tree(const std::vector<CoarsePairReport>& pairs, std::size_t n) {
  RingTree t{std::vector<Eigen::Isometry3d>(n, Eigen::Isometry3d::Identity()), std::vector<bool>(n, false), std::vector<bool>(pairs.size(), false)};
  t.placed[0] = true;
  for (std::size_t added = 1; added < n; ++added) {
    std::size_t best = pairs.size();
    for (std::size_t k = 0; k < pairs.size(); ++k)
      if (pairs[k].accepted && neighbours(pairs[k], n) && t.placed[pairs[k].source] != t.placed[pairs[k].target] &&
          (best == pairs.size() || pairs[k].icp_overlap > pairs[best].icp_overlap))
        best = k;
    if (best == pairs.size()) break;
    const CoarsePairReport& p = pairs[best];
    if (t.placed[p.target]) t.world[p.source] = t.world[p.target] * p.target_from_source;
    else t.world[p.target] = t.world[p.source] * p.target_from_source.inverse();
    t.placed[p.source] = t.placed[p.target] = true;
    t.in_tree[best] = true;
  }
  return t;
}
}  // namespace

// Pairs farther apart in the order only check the tree: on a part symmetric under a half
// turn, views two stops apart match the wrong way round as well as the right one (and
// with more overlap), consistently, so a chain through them is wrong everywhere at once.
std::vector<Eigen::Isometry3d> chain_pairs(std::vector<CoarsePairReport>& pairs, std::size_t n) {
  RingTree t = neighbour_tree(pairs, n);
  // The gap's ends are placed the other way round the loop; its views, once it closes.
  if (close_the_gap(pairs, t.world, t.placed, n)) t = neighbour_tree(pairs, n);
  for (std::size_t v = 0; v < n; ++v) {
    if (t.placed[v]) continue;
    std::string why;
    for (const auto& p : pairs)
      if (p.source == v || p.target == v)
        why += fmt::format("; pair ({}, {}): {}", p.source, p.target,
                           !p.accepted ? p.why : neighbours(p, n) ? "accepted, but not connected to view 0" : "accepted, but only neighbours in capture order place views");
    throw Error("", fmt::format("view {}", v), fmt::format("cannot be placed without a prior{}", why));
  }
  check_cycles(pairs, t.in_tree, t.world, n);
  return t.world;
}

std::vector<CoarsePairReport> match_neighbours(const std::vector<PointCloud>& views, const CoarseOptions& o, std::size_t reach,
                                               const Progress& progress) {
  if (views.size() < 2) throw Error("", "views", fmt::format("{} view(s): registration needs at least two", views.size()));
  if (reach < 1) throw Error("", "reach", "each view needs at least its next neighbour");
  double diagonal = 0;
  for (std::size_t v = 0; v < views.size(); ++v) {
    if (!views[v].has_normals()) throw Error("", fmt::format("view {}", v), "needs normals");
    if (views[v].size() < 100) throw Error("", fmt::format("view {}", v), fmt::format("{} points: too few to register", views[v].size()));
    diagonal = std::max(diagonal, robust_diagonal(views[v].positions));
  }
  std::vector<FeatureCloud> described;
  for (std::size_t v = 0; v < views.size(); ++v) {
    described.push_back(describe(views[v], o.voxel * diagonal, o));
    report(progress, "features", static_cast<double>(v + 1) / static_cast<double>(views.size()));
  }
  std::vector<CoarsePairReport> pairs;
  const std::size_t n = views.size();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t r = 1; r <= reach; ++r) {
      const std::size_t j = (i + r) % n;
      const bool seen = std::any_of(pairs.begin(), pairs.end(), [&](const CoarsePairReport& p) {
        return (p.source == i && p.target == j) || (p.source == j && p.target == i);
      });
      if (j == i || seen) continue;
      CoarsePairReport p;
      p.source = i;
      p.target = j;
      p.coarse = match_views(described[i], described[j], o);
      if (p.coarse.accepted()) refine_pair(p, views, described, diagonal, o, p.coarse.target_from_source);
      else if (o.resolve_rivals && !p.coarse.rivals.empty()) resolve_rivals(p, views, described, diagonal, o);
      else p.why = "features: " + p.coarse.why;
      pairs.push_back(std::move(p));
      report(progress, "coarse", static_cast<double>(pairs.size()) / static_cast<double>(n * std::min(reach, n - 1)));
    }
  return pairs;
}

CoarsePriors coarse_priors(const std::vector<PointCloud>& views, const CoarseOptions& o, std::size_t reach, const Progress& progress) {
  const auto t0 = SteadyClock::now();
  CoarsePriors out;
  out.pairs = match_neighbours(views, o, reach, progress);
  out.world_from_view = chain_pairs(out.pairs, views.size());
  out.seconds = seconds_since(t0);
  return out;
}

}  // namespace scanpipe
