#include "registration/pair_form.hpp"

#include <Eigen/Eigenvalues>

#include "registration/so3.hpp"

namespace scanpipe::pair_form {

Vector16 coefficients(const Eigen::Vector3d& p, const Eigen::Vector3d& np, const Eigen::Vector3d& q, const Eigen::Vector3d& n, double w,
                      double symmetry) {
  Vector16 a;
  const Eigen::Vector3d m = symmetry * np;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) a[3 * r + c] = w * (p[r] * n[c] - m[r] * q[c]);  // p^T M n - n_p^T M q
  a.segment<3>(9) = w * m;
  a.segment<3>(12) = w * n;
  a[15] = w * (m.dot(p) - n.dot(q));
  return a;
}

void motion_features(const double* xi, const double* xj, Vector16& z, Eigen::Matrix<double, 16, 12>* dz) {
  const Eigen::Matrix3d Ri = so3::rotation(xi), Rj = so3::rotation(xj);
  const Eigen::Vector3d d = Eigen::Vector3d(xi[3], xi[4], xi[5]) - Eigen::Vector3d(xj[3], xj[4], xj[5]);
  const Eigen::Matrix3d M = Ri.transpose() * Rj;
  const Eigen::Vector3d si = Ri.transpose() * d, sj = Rj.transpose() * d;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) z[3 * r + c] = M(r, c);
  z.segment<3>(9) = si;
  z.segment<3>(12) = sj;
  z[15] = 1;
  if (!dz) return;
  // R(w + e) = R(w) exp([Jr e]x) (so3.hpp): with G = [Jr_i e_a]x, dR_i^T = -G R_i^T, so
  // dM/dw_i = -G M and ds_i/dw_i = -G s_i; likewise dM/dw_j = M H, ds_j/dw_j = -H s_j.
  const Eigen::Matrix3d Ji = so3::right_jacobian(xi), Jj = so3::right_jacobian(xj);
  dz->setZero();
  for (int a = 0; a < 3; ++a) {
    const Eigen::Matrix3d G = so3::skew(Ji.col(a)), H = so3::skew(Jj.col(a));
    const Eigen::Matrix3d dMi = -G * M, dMj = M * H;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        (*dz)(3 * r + c, a) = dMi(r, c);
        (*dz)(3 * r + c, 6 + a) = dMj(r, c);
      }
    dz->block<3, 1>(9, a) = -G * si;
    dz->block<3, 1>(12, 6 + a) = -H * sj;
  }
  dz->block<3, 3>(9, 3) = Ri.transpose();
  dz->block<3, 3>(9, 9) = -Ri.transpose();
  dz->block<3, 3>(12, 3) = Rj.transpose();
  dz->block<3, 3>(12, 9) = -Rj.transpose();
}

Matrix16 square_root(const Matrix16& A) {
  const Eigen::SelfAdjointEigenSolver<Matrix16> eig(A);
  const Vector16 root = eig.eigenvalues().cwiseMax(0).cwiseSqrt();
  return root.asDiagonal() * eig.eigenvectors().transpose();
}

bool FormCost::Evaluate(double const* const* x, double* residuals, double** jacobians) const {
  Vector16 z;
  Eigen::Matrix<double, 16, 12> dz;
  const bool jacobian = jacobians && (jacobians[0] || jacobians[1]);
  motion_features(x[0], x[1], z, jacobian ? &dz : nullptr);
  Eigen::Map<Vector16> r(residuals);
  r = F_ * z;
  if (!jacobian) return true;
  const Eigen::Matrix<double, 16, 12> J = F_ * dz;
  using Block = Eigen::Matrix<double, 16, 6, Eigen::RowMajor>;
  for (int b = 0; b < 2; ++b)
    if (jacobians[b]) {
      Eigen::Map<Block> Jb(jacobians[b]);
      Jb = J.middleCols<6>(6 * b);
    }
  return true;
}

}  // namespace scanpipe::pair_form
