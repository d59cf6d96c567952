#pragma once
// Rotations as Ceres' angle-axis vectors w (R = exp([w]x)) and the derivatives the ICP
// costs need, in closed form: a point-to-plane residual's Jacobian is a few cross
// products per pair once R and the right Jacobian are known per view, where automatic
// differentiation pushes a 6- or 12-wide dual number through every rotation of every pair.
#include <ceres/rotation.h>

#include <Eigen/Core>
#include <cmath>

namespace scanpipe::so3 {

inline Eigen::Matrix3d rotation(const double* w) {
  Eigen::Matrix3d R;
  ceres::AngleAxisToRotationMatrix(w, ceres::ColumnMajorAdapter3x3(R.data()));
  return R;
}

inline Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d S;
  S << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return S;
}

// The right Jacobian: R(w + d) = R(w) exp([Jr(w) d]x) to first order in d, hence
// d(R(w) p)/dw = -R(w) [p]x Jr(w).
inline Eigen::Matrix3d right_jacobian(const double* w) {
  const Eigen::Vector3d v(w[0], w[1], w[2]);
  const double t2 = v.squaredNorm();
  const Eigen::Matrix3d W = skew(v);
  if (t2 < 1e-10) return Eigen::Matrix3d::Identity() - 0.5 * W + W * W / 6;
  const double t = std::sqrt(t2);
  return Eigen::Matrix3d::Identity() - (1 - std::cos(t)) / t2 * W + (t - std::sin(t)) / (t2 * t) * W * W;
}

// d(m . R(w) p)/dw for a fixed vector m, given R = R(w) and Jr = Jr(w): -((R^T m) x p)^T Jr.
inline Eigen::RowVector3d dot_rotated_jacobian(const Eigen::Vector3d& m, const Eigen::Matrix3d& R, const Eigen::Matrix3d& Jr,
                                               const Eigen::Vector3d& p) {
  return -((R.transpose() * m).cross(p)).transpose() * Jr;
}

}  // namespace scanpipe::so3
