#include "core/kdtree.hpp"

#include <nanoflann.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>

#include "core/error.hpp"
#include "core/point_cloud.hpp"

namespace scanpipe {

namespace {
struct Adaptor {
  std::span<const Eigen::Vector3d> pts;
  std::size_t kdtree_get_point_count() const { return pts.size(); }
  double kdtree_get_pt(std::size_t i, std::size_t d) const { return pts[i][static_cast<Eigen::Index>(d)]; }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};
using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Adaptor, double, std::uint32_t>,
                                                 Adaptor, 3, std::uint32_t>;

// 21 bits per axis interleaved.
std::uint64_t spread_bits(std::uint64_t v) {
  v &= 0x1fffff;
  v = (v | v << 32) & 0x1f00000000ffffull;
  v = (v | v << 16) & 0x1f0000ff0000ffull;
  v = (v | v << 8) & 0x100f00f00f00f00full;
  v = (v | v << 4) & 0x10c30c30c30c30c3ull;
  v = (v | v << 2) & 0x1249249249249249ull;
  return v;
}

std::vector<std::uint32_t> morton_order(std::span<const Eigen::Vector3d> pts) {
  std::vector<std::uint32_t> order(pts.size());
  if (pts.empty()) return order;
  Eigen::Vector3d lo = pts[0], hi = pts[0];
  for (const auto& p : pts) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double extent = std::max((hi - lo).maxCoeff(), 1e-300);
  const double scale = static_cast<double>((1u << 21) - 1) / extent;
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keys(pts.size());
  const long n = static_cast<long>(pts.size());
#pragma omp parallel for schedule(static)
  for (long i = 0; i < n; ++i) {
    const Eigen::Vector3d q = (pts[static_cast<std::size_t>(i)] - lo) * scale;
    keys[static_cast<std::size_t>(i)] = {spread_bits(static_cast<std::uint64_t>(q.x())) |
                                             spread_bits(static_cast<std::uint64_t>(q.y())) << 1 |
                                             spread_bits(static_cast<std::uint64_t>(q.z())) << 2,
                                         static_cast<std::uint32_t>(i)};
  }
  std::sort(keys.begin(), keys.end());
  for (std::size_t i = 0; i < keys.size(); ++i) order[i] = keys[i].second;
  return order;
}
}  // namespace

struct KdTree::Index {
  std::vector<Eigen::Vector3d> local;  // the points in Morton order
  Adaptor adaptor;
  Tree tree;
  Index(std::vector<Eigen::Vector3d> p, std::size_t leaf)
      : local(std::move(p)), adaptor{local}, tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(leaf)) {}
};

KdTree::KdTree(std::span<const Eigen::Vector3d> points, std::size_t leaf_size)
    : points_(points), order_(morton_order(points)), index_(std::make_unique<Index>(gathered(points, order_), leaf_size)) {}
KdTree::~KdTree() = default;
KdTree::KdTree(KdTree&&) noexcept = default;
KdTree& KdTree::operator=(KdTree&&) noexcept = default;

struct LazyKdTree::Once {
  std::once_flag flag;
  std::unique_ptr<KdTree> tree;
  std::atomic<bool> built{false};
};

LazyKdTree::LazyKdTree(std::span<const Eigen::Vector3d> points) : points_(points), once_(std::make_unique<Once>()) {}
LazyKdTree::LazyKdTree() = default;
LazyKdTree::~LazyKdTree() = default;
LazyKdTree::LazyKdTree(LazyKdTree&&) noexcept = default;
LazyKdTree& LazyKdTree::operator=(LazyKdTree&&) noexcept = default;

const KdTree& LazyKdTree::tree() const {
  if (!once_) throw Error("", "k-d tree", "asked of an empty LazyKdTree (no points given)");
  std::call_once(once_->flag, [this] {
    once_->tree = std::make_unique<KdTree>(points_);
    once_->built = true;
  });
  return *once_->tree;
}

bool LazyKdTree::built() const { return once_ && once_->built; }

std::size_t KdTree::knn(const Eigen::Vector3d& q, std::size_t k, std::uint32_t* indices, double* sq) const {
  if (points_.empty() || k == 0) return 0;
  const std::size_t found = index_->tree.knnSearch(q.data(), k, indices, sq);
  for (std::size_t j = 0; j < found; ++j) indices[j] = order_[indices[j]];
  return found;
}

std::size_t KdTree::knn_within(const Eigen::Vector3d& q, std::size_t k, double max_distance, std::uint32_t* indices, double* sq) const {
  if (points_.empty() || k == 0 || !(max_distance >= 0)) return 0;
  nanoflann::KNNResultSet<double, std::uint32_t, std::size_t> result(k);
  result.init(indices, sq);
  // The worst distance starts at the bound instead of infinity (just above its square: a
  // point at exactly max_distance is within).
  sq[k - 1] = std::nextafter(max_distance * max_distance, std::numeric_limits<double>::infinity());
  index_->tree.findNeighbors(result, q.data(), nanoflann::SearchParams());
  const std::size_t found = result.size();
  for (std::size_t j = 0; j < found; ++j) indices[j] = order_[indices[j]];
  return found;
}

namespace {
float rounded_up(double d) {
  const float f = static_cast<float>(d);
  return f < d ? std::nextafter(f, std::numeric_limits<float>::infinity()) : f;
}
float rounded_down(double d) {
  const float f = static_cast<float>(d);
  return f > d ? std::nextafter(f, -std::numeric_limits<float>::infinity()) : f;
}
}  // namespace

bool still_nearest(const TrackedNearest& t, const Eigen::Vector3d& q, double max_distance) {
  // Each stored coordinate is within 2^-24 of its size of the searched one: the move is
  // over-counted by at most sqrt(3) times that (NaN before the first search: the tests fail).
  const Eigen::Vector3d at = t.searched_at.cast<double>();
  const double moved = (q - at).norm() + at.cwiseAbs().maxCoeff() * 0x1p-23;
  return t.distance == std::numeric_limits<float>::infinity() ? t.second - moved > max_distance : t.distance + moved < t.second - moved;
}

void record_search(TrackedNearest& t, const Eigen::Vector3d& q, double bound, std::size_t found, const std::uint32_t* indices,
                   const double* squared_distances) {
  t.searched_at = q.cast<float>();
  t.index = found > 0 ? indices[0] : 0;
  t.distance = found > 0 ? rounded_up(std::sqrt(squared_distances[0])) : std::numeric_limits<float>::infinity();
  t.second = rounded_down(found > 1 ? std::sqrt(squared_distances[1]) : bound);
}

bool tracked_answer(const TrackedNearest& t, std::span<const Eigen::Vector3d> points, const Eigen::Vector3d& q, double max_distance,
                    std::uint32_t& index) {
  if (t.distance == std::numeric_limits<float>::infinity()) return false;
  index = t.index;
  return (points[index] - q).squaredNorm() <= max_distance * max_distance;
}

bool nearest_within(const KdTree& tree, const Eigen::Vector3d& q, double max_distance, double bound, TrackedNearest& t, std::uint32_t& index) {
  if (!still_nearest(t, q, max_distance)) {
    std::uint32_t found[2] = {0, 0};
    double d2[2];
    record_search(t, q, bound, tree.knn_within(q, 2, bound, found, d2), found, d2);
  }
  return tracked_answer(t, tree.points(), q, max_distance, index);
}

void KdTree::ordered_radius(const Eigen::Vector3d& q, double r, std::vector<std::pair<std::uint32_t, double>>& out,
                            bool sorted) const {
  out.clear();
  if (points_.empty()) return;
  nanoflann::SearchParams params;
  params.sorted = sorted;
  index_->tree.radiusSearch(q.data(), r * r, out, params);
}

void KdTree::radius(const Eigen::Vector3d& q, double r, std::vector<std::pair<std::uint32_t, double>>& out,
                    bool sorted) const {
  ordered_radius(q, r, out, sorted);
  for (auto& h : out) h.first = order_[h.first];
}

std::span<const Eigen::Vector3d> KdTree::ordered_points() const { return index_->local; }

Neighbours knn_batch(const KdTree& tree, std::span<const Eigen::Vector3d> queries, std::size_t k) {
  Neighbours nb;
  nb.k = k;
  nb.indices.resize(queries.size() * k);
  nb.squared_distances.resize(queries.size() * k);
  if (k == 0 || tree.size() == 0) return nb;
  const long n = static_cast<long>(queries.size());
#pragma omp parallel
  {
    std::vector<std::uint32_t> idx(k);
    std::vector<double> d(k);
#pragma omp for schedule(static)
    for (long i = 0; i < n; ++i) {
      const std::size_t found = tree.knn(queries[static_cast<std::size_t>(i)], k, idx.data(), d.data());
      for (std::size_t j = 0; j < k; ++j) {
        const std::size_t s = j < found ? j : found - 1;
        nb.indices[static_cast<std::size_t>(i) * k + j] = idx[s];
        nb.squared_distances[static_cast<std::size_t>(i) * k + j] = static_cast<float>(d[s]);
      }
    }
  }
  return nb;
}

std::vector<std::vector<std::uint32_t>> radius_batch(const KdTree& tree, std::span<const Eigen::Vector3d> queries,
                                                     double radius) {
  std::vector<std::vector<std::uint32_t>> out(queries.size());
  const long n = static_cast<long>(queries.size());
#pragma omp parallel
  {
    std::vector<std::pair<std::uint32_t, double>> hits;
#pragma omp for schedule(dynamic, 256)
    for (long i = 0; i < n; ++i) {
      tree.radius(queries[static_cast<std::size_t>(i)], radius, hits, false);
      auto& row = out[static_cast<std::size_t>(i)];
      row.reserve(hits.size());
      for (const auto& h : hits) row.push_back(h.first);
    }
  }
  return out;
}

}  // namespace scanpipe
