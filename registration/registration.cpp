#include "registration/registration.hpp"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <cmath>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/kdtree.hpp"

namespace scanpipe {
namespace {
// r = n . (R p + t - q): the distance of the moved source point to the target's tangent plane.
struct PointToPlane {
  Eigen::Vector3d p, q, n;
  template <typename T>
  bool operator()(const T* rotation, const T* translation, T* residual) const {
    const Eigen::Map<const Eigen::Quaternion<T>> R(rotation);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t(translation);
    const Eigen::Matrix<T, 3, 1> moved = R * p.cast<T>() + t;
    residual[0] = n.cast<T>().dot(moved - q.cast<T>());
    return true;
  }
};
}  // namespace

IcpResult icp_point_to_plane(const PointCloud& source, const PointCloud& target, const IcpOptions& o,
                             const Eigen::Isometry3d& initial) {
  if (source.empty() || target.empty()) throw Error("", "icp", "both clouds need points");
  if (!target.has_normals()) throw Error("", "icp", "the target needs normals for point-to-plane distances");
  if (o.max_iterations < 1) throw Error("", "max_iterations", "must be at least 1");
  const double diag = bounding_box(target.positions).diagonal();
  const double max_d = o.max_correspondence > 0 ? o.max_correspondence : 0.05 * diag;
  const double huber = o.huber > 0 ? o.huber : 0.25 * max_d;
  const KdTree tree(target.positions);
  const std::size_t stride = std::max<std::size_t>(1, source.size() / std::max<std::size_t>(1, o.max_points));

  Eigen::Quaterniond q(initial.linear());
  Eigen::Vector3d t = initial.translation();
  IcpResult res;
  for (int it = 0; it < o.max_iterations; ++it) {
    ceres::Problem problem;
    double rot[4] = {q.x(), q.y(), q.z(), q.w()};  // Eigen's storage order
    double tr[3] = {t.x(), t.y(), t.z()};
    std::size_t pairs = 0;
    for (std::size_t i = 0; i < source.size(); i += stride) {
      const Eigen::Vector3d moved = q * source.positions[i] + t;
      std::uint32_t j;
      double d2;
      if (tree.knn(moved, 1, &j, &d2) == 0 || d2 > max_d * max_d) continue;
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PointToPlane, 1, 4, 3>(
                                   new PointToPlane{source.positions[i], target.positions[j], target.normals[j]}),
                               new ceres::HuberLoss(huber), rot, tr);
      ++pairs;
    }
    if (pairs < 6) throw Error("", "icp", fmt::format("only {} pairs within {:.4g}: the clouds do not overlap from this start", pairs, max_d));
    problem.SetManifold(rot, new ceres::EigenQuaternionManifold());
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_QR;
    so.max_num_iterations = 10;
    so.num_threads = 1;
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    const Eigen::Quaterniond q_new(rot[3], rot[0], rot[1], rot[2]);
    const Eigen::Vector3d t_new(tr[0], tr[1], tr[2]);
    const double change = q_new.angularDistance(q) + (t_new - t).norm() / diag;
    q = q_new.normalized();
    t = t_new;
    res.iterations = it + 1;
    res.pairs = pairs;
    res.rms = std::sqrt(2 * summary.final_cost / static_cast<double>(pairs));
    if (change < o.convergence) break;
  }
  res.target_from_source.linear() = q.toRotationMatrix();
  res.target_from_source.translation() = t;
  return res;
}

}  // namespace scanpipe
