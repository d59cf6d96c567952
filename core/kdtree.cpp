#include "core/kdtree.hpp"

#include <nanoflann.hpp>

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
}  // namespace

struct KdTree::Index {
  Adaptor adaptor;
  Tree tree;
  Index(std::span<const Eigen::Vector3d> p, std::size_t leaf)
      : adaptor{p}, tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(leaf)) {}
};

KdTree::KdTree(std::span<const Eigen::Vector3d> points, std::size_t leaf_size)
    : points_(points), index_(std::make_unique<Index>(points, leaf_size)) {}
KdTree::~KdTree() = default;
KdTree::KdTree(KdTree&&) noexcept = default;
KdTree& KdTree::operator=(KdTree&&) noexcept = default;

std::size_t KdTree::knn(const Eigen::Vector3d& q, std::size_t k, std::uint32_t* indices, double* sq) const {
  if (points_.empty() || k == 0) return 0;
  return index_->tree.knnSearch(q.data(), k, indices, sq);
}

void KdTree::radius(const Eigen::Vector3d& q, double r, std::vector<std::pair<std::uint32_t, double>>& out,
                    bool sorted) const {
  out.clear();
  if (points_.empty()) return;
  nanoflann::SearchParams params;
  params.sorted = sorted;
  index_->tree.radiusSearch(q.data(), r * r, out, params);
}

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
