#include "simplify/metrics.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/kdtree.hpp"

namespace scanpipe {
namespace {

struct Vertex2 {
  Eigen::Vector2d x;
  int edge;  // the neighbour whose bisector made the polygon edge that ends here (-1: the square)
};

// Clips the convex polygon by { x : x . q <= |q|^2 / 2 }, the half-plane nearer the
// origin (p) than q. Vertex i starts the edge (i, i+1), labelled by vertices[i].edge.
void clip(std::vector<Vertex2>& poly, const Eigen::Vector2d& q, int label, std::vector<Vertex2>& out) {
  const double c = 0.5 * q.squaredNorm();
  out.clear();
  const std::size_t n = poly.size();
  for (std::size_t i = 0; i < n; ++i) {
    const Vertex2& a = poly[i];
    const Vertex2& b = poly[(i + 1) % n];
    const double da = a.x.dot(q) - c, db = b.x.dot(q) - c;
    if (da <= 0) out.push_back(a);
    if ((da <= 0) != (db <= 0)) {
      const double t = da / (da - db);
      const Eigen::Vector2d x = a.x + t * (b.x - a.x);
      // Entering the kept side: the new edge continues a's edge; leaving it: the bisector's.
      out.push_back(Vertex2{x, da <= 0 ? label : a.edge});
    }
  }
  poly.swap(out);
}

double point_triangle_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                               const Eigen::Vector3d& c, Eigen::Vector3d& closest) {
  // Ericson, Real-Time Collision Detection, 5.1.5.
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return ((closest = a) - p).norm();
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return ((closest = b) - p).norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return ((closest = a + (d1 / (d1 - d3)) * ab) - p).norm();
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return ((closest = c) - p).norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return ((closest = a + (d2 / (d2 - d6)) * ac) - p).norm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return ((closest = b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b)) - p).norm();
  const double denom = 1.0 / (va + vb + vc);
  closest = a + ab * (vb * denom) + ac * (vc * denom);
  return (closest - p).norm();
}

}  // namespace

std::vector<std::array<std::uint32_t, 3>> umbrella_triangulation(const PointCloud& c, const TriangulationOptions& o) {
  if (!c.has_normals()) throw Error("", "normals", "the simplified cloud needs normals for its tangent planes");
  if (o.k < 3) throw Error("", "k", "an umbrella needs at least 3 neighbours");
  const std::size_t n = c.size();
  if (n < 3) return {};
  const KdTree tree(c.positions);
  const std::size_t k = std::min(o.k + 1, n);
  std::vector<std::vector<std::array<std::uint32_t, 3>>> per(n);
  const long nn = static_cast<long>(n);
#pragma omp parallel
  {
    std::vector<std::uint32_t> idx(k);
    std::vector<double> d2(k);
    std::vector<Vertex2> poly, tmp;
    std::vector<Eigen::Vector2d> q2;
#pragma omp for schedule(dynamic, 256)
    for (long ii = 0; ii < nn; ++ii) {
      const std::size_t i = static_cast<std::size_t>(ii);
      const std::size_t found = tree.knn(c.positions[i], k, idx.data(), d2.data());
      const Eigen::Vector3d nrm = c.normals[i].normalized();
      const Eigen::Vector3d u = nrm.unitOrthogonal(), v = nrm.cross(u);
      q2.clear();
      double r = 0;
      std::vector<std::uint32_t> nb;
      for (std::size_t j = 0; j < found; ++j) {
        if (idx[j] == i) continue;
        const Eigen::Vector3d d = c.positions[idx[j]] - c.positions[i];
        Eigen::Vector2d x(d.dot(u), d.dot(v));
        if (x.squaredNorm() <= 0) continue;
        x *= d.norm() / x.norm();  // keep the 3D distance (a discrete log map): curved umbrellas agree better
        q2.push_back(x);
        nb.push_back(idx[j]);
        r = std::max(r, x.norm());
      }
      if (nb.size() < 2) continue;
      // The clipping square: twice the farthest neighbour. A cell vertex beyond it is the
      // circumcentre of a triangle too thin to trust; a cell reaching it is open (a border).
      const double R = 2 * r;
      poly = {{{-R, -R}, -1}, {{R, -R}, -1}, {{R, R}, -1}, {{-R, R}, -1}};
      for (std::size_t j = 0; j < nb.size() && !poly.empty(); ++j) clip(poly, q2[j], static_cast<int>(j), tmp);
      const std::size_t m = poly.size();
      for (std::size_t e = 0; e < m; ++e) {
        const int a = poly[e].edge, b = poly[(e + 1) % m].edge;
        if (a < 0 || b < 0 || a == b) continue;
        std::array<std::uint32_t, 3> t{static_cast<std::uint32_t>(i), nb[static_cast<std::size_t>(a)], nb[static_cast<std::size_t>(b)]};
        std::sort(t.begin(), t.end());
        per[i].push_back(t);
      }
    }
  }
  std::vector<std::array<std::uint32_t, 3>> all;
  for (auto& p : per) all.insert(all.end(), p.begin(), p.end());
  std::sort(all.begin(), all.end());
  all.erase(std::unique(all.begin(), all.end()), all.end());
  return all;
}

SimplificationError simplification_error(const PointCloud& original, const PointCloud& simplified,
                                         const TriangulationOptions& o, const Progress& progress) {
  if (original.empty()) throw Error("", "original", "the original cloud is empty");
  if (simplified.empty()) throw Error("", "simplified", "the simplified cloud is empty");
  SimplificationError e;
  e.original_points = original.size();
  e.simplified_points = simplified.size();
  e.diagonal = bounding_box(original.positions).diagonal();
  report(progress, "triangulation", 0);
  const auto tris = umbrella_triangulation(simplified, o);
  e.triangles = tris.size();

  // Eq. 3 over the unique edges.
  std::vector<std::pair<std::uint32_t, std::uint32_t>> edges;
  edges.reserve(tris.size() * 3);
  for (const auto& t : tris) {
    edges.emplace_back(t[0], t[1]);
    edges.emplace_back(t[1], t[2]);
    edges.emplace_back(t[0], t[2]);
  }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  const auto& sp = simplified.positions;
  double sum = 0, sum2 = 0;
  for (const auto& [a, b] : edges) sum += (sp[a] - sp[b]).norm();
  if (!edges.empty()) {
    e.edge_mean = sum / static_cast<double>(edges.size());
    for (const auto& [a, b] : edges) sum2 += std::pow((sp[a] - sp[b]).norm() - e.edge_mean, 2);
    e.sigma = edges.size() > 1 ? std::sqrt(sum2 / static_cast<double>(edges.size() - 1)) : 0;
  }

  // Triangles incident to each vertex, so a query tests the triangles around its nearest
  // simplified points.
  std::vector<std::uint32_t> start(sp.size() + 1, 0), incident(tris.size() * 3);
  for (const auto& t : tris)
    for (auto v : t) ++start[v + 1];
  for (std::size_t i = 0; i < sp.size(); ++i) start[i + 1] += start[i];
  std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
  for (std::size_t t = 0; t < tris.size(); ++t)
    for (auto v : tris[t]) incident[fill[v]++] = static_cast<std::uint32_t>(t);

  report(progress, "distances", 0.3);
  const KdTree tree(sp);
  const std::size_t kq = std::min<std::size_t>(8, sp.size());
  const double hole = 0.01 * e.diagonal;
  const long n = static_cast<long>(original.size());
  double dsum = 0, dmax = 0, ssum = 0;
  std::size_t holes = 0;
#pragma omp parallel reduction(+ : dsum, ssum, holes) reduction(max : dmax)
  {
    std::vector<std::uint32_t> idx(kq);
    std::vector<double> d2(kq);
#pragma omp for schedule(static)
    for (long ii = 0; ii < n; ++ii) {
      const Eigen::Vector3d& q = original.positions[static_cast<std::size_t>(ii)];
      const std::size_t found = tree.knn(q, kq, idx.data(), d2.data());
      double best = std::sqrt(d2[0]);  // no triangle around: the nearest point itself
      Eigen::Vector3d bar = sp[idx[0]], cp;
      for (std::size_t j = 0; j < found; ++j)
        for (std::uint32_t e2 = start[idx[j]]; e2 < start[idx[j] + 1]; ++e2) {
          const auto& t = tris[incident[e2]];
          const double d = point_triangle_distance(q, sp[t[0]], sp[t[1]], sp[t[2]], cp);
          if (d < best) {
            best = d;
            bar = cp;
          }
        }
      dsum += best;
      dmax = std::max(dmax, best);
      holes += best > hole;
      const double sign = original.has_normals() && original.normals[static_cast<std::size_t>(ii)].dot(bar - q) < 0 ? -1 : 1;
      ssum += sign * best;
    }
  }
  e.delta_avg = dsum / static_cast<double>(n);
  e.delta_max = dmax;
  e.signed_mean = ssum / static_cast<double>(n);
  e.hole_share = static_cast<double>(holes) / static_cast<double>(n);
  report(progress, "distances", 1);
  return e;
}

namespace {
// The closest point of triangle abc to p (Ericson, Real-Time Collision Detection, 5.1.5).
Eigen::Vector3d closest_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + d1 / (d1 - d3) * ab;
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + d2 / (d2 - d6) * ac;
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b);
  const double denom = 1 / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}


// A bounding-box tree over the triangles, for exact nearest-triangle queries: a mesh's
// triangles can differ in size by orders of magnitude (a CAD part's flat faces are a few
// long slivers beside finely cut fillets), so no count of nearest centroids is sure to hold
// the nearest triangle. Boxes prune: a subtree is skipped when its box is farther than the
// best distance found so far.
struct TriangleTree {
  struct Node {
    Eigen::AlignedBox3d box;
    std::uint32_t first = 0, count = 0;  // a leaf's triangles: order[first, first + count)
    std::uint32_t left = 0, right = 0;   // an inner node's children (count == 0)
  };
  const Mesh& mesh;
  std::vector<std::uint32_t> order;
  std::vector<Node> nodes;

  explicit TriangleTree(const Mesh& m) : mesh(m), order(m.triangles.size()) {
    std::vector<Eigen::Vector3d> centroid(m.triangles.size());
    for (std::size_t t = 0; t < m.triangles.size(); ++t) {
      order[t] = static_cast<std::uint32_t>(t);
      centroid[t] = (corner(t, 0) + corner(t, 1) + corner(t, 2)) / 3;
    }
    nodes.reserve(m.triangles.size() / 2 + 1);
    build(0, static_cast<std::uint32_t>(order.size()), centroid);
  }
  const Eigen::Vector3d& corner(std::size_t t, int k) const { return mesh.vertices.positions[mesh.triangles[t][static_cast<std::size_t>(k)]]; }

  // Median split of the centroids along their box's longest axis, down to 4 triangles.
  std::uint32_t build(std::uint32_t first, std::uint32_t count, const std::vector<Eigen::Vector3d>& centroid) {
    const auto id = static_cast<std::uint32_t>(nodes.size());
    nodes.emplace_back();
    Eigen::AlignedBox3d box, centres;
    for (std::uint32_t k = first; k < first + count; ++k) {
      for (int c = 0; c < 3; ++c) box.extend(corner(order[k], c));
      centres.extend(centroid[order[k]]);
    }
    nodes[id].box = box;
    if (count <= 4) {
      nodes[id].first = first;
      nodes[id].count = count;
      return id;
    }
    Eigen::Index axis;
    centres.sizes().maxCoeff(&axis);
    const std::uint32_t half = count / 2;
    std::nth_element(order.begin() + first, order.begin() + first + half, order.begin() + first + count,
                     [&](std::uint32_t a, std::uint32_t b) { return centroid[a][axis] < centroid[b][axis]; });
    const std::uint32_t left = build(first, half, centroid);
    const std::uint32_t right = build(first + half, count - half, centroid);
    nodes[id].left = left;
    nodes[id].right = right;
    return id;
  }

  // The squared distance from p to the nearest triangle, nearer child first.
  double squared_distance(const Eigen::Vector3d& p) const {
    double best = std::numeric_limits<double>::infinity();
    // Depth-first: at most two entries per level of a tree of depth log2(triangles / 4).
    std::array<std::uint32_t, 128> stack;
    std::size_t top = 0;
    stack[top++] = 0;
    while (top > 0) {
      const Node& n = nodes[stack[--top]];
      if (n.box.squaredExteriorDistance(p) >= best) continue;
      if (n.count > 0) {
        for (std::uint32_t k = n.first; k < n.first + n.count; ++k) {
          const std::size_t t = order[k];
          best = std::min(best, (closest_on_triangle(p, corner(t, 0), corner(t, 1), corner(t, 2)) - p).squaredNorm());
        }
        continue;
      }
      const bool left_first = nodes[n.left].box.squaredExteriorDistance(p) <= nodes[n.right].box.squaredExteriorDistance(p);
      stack[top++] = left_first ? n.right : n.left;
      stack[top++] = left_first ? n.left : n.right;
    }
    return best;
  }
};
}  // namespace

struct MeshIndex::Tree : TriangleTree {
  using TriangleTree::TriangleTree;
};

MeshIndex::MeshIndex(const Mesh& mesh) {
  if (mesh.triangles.empty()) throw Error("", "mesh", "has no triangles to measure against");
  tree_ = std::make_unique<Tree>(mesh);
  diagonal_ = bounding_box(mesh.vertices.positions).diagonal();
}
MeshIndex::~MeshIndex() = default;

MeshDistance distance_to_mesh(const PointCloud& cloud, const Mesh& mesh) { return distance_to_mesh(cloud, MeshIndex(mesh)); }

MeshDistance distance_to_mesh(const PointCloud& cloud, const MeshIndex& index) {
  const TriangleTree& tree = *index.tree_;
  MeshDistance out;
  out.diagonal = index.diagonal_;
  out.points = cloud.size();
  // Each point's distance in parallel, summed in order after: a reduction across threads
  // would add in the order the threads took the points, and the mean's last bits would
  // differ from run to run.
  std::vector<double> dist(cloud.size());
#pragma omp parallel for schedule(dynamic, 1024)
  for (std::size_t i = 0; i < cloud.size(); ++i) dist[i] = std::sqrt(tree.squared_distance(cloud.positions[i]));
  double sum = 0, sum2 = 0, worst = 0;
  for (const double d : dist) {
    sum += d;
    sum2 += d * d;
    worst = std::max(worst, d);
  }
  if (cloud.size()) {
    out.mean = sum / static_cast<double>(cloud.size());
    out.rms = std::sqrt(sum2 / static_cast<double>(cloud.size()));
  }
  out.max = worst;
  return out;
}

}  // namespace scanpipe
