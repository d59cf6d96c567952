#pragma once
// The least-squares cost of ICP over fixed pairs, compressed exactly into a 16 x 16
// quadratic form (internal to registration/; docs/registration.md, "The cost as a form").
//
// Between two correspondence refreshes the pairs and their robust weights are fixed, and
// each residual used here is linear in 16 numbers of the two views' motions. A sample p
// (normal n_p) of view i paired with q (normal n) of view j, the views moved by (R_i, t_i)
// and (R_j, t_j):
//   symmetric (Rusinkiewicz 2019): r = w (R_i n_p + R_j n) . (R_i p + t_i - R_j q - t_j)
//                                    = w (n_p.p - n.q + p^T M n - n_p^T M q + n_p.s_i + n.s_j)
//   point to plane:                r = w (R_j n) . (R_i p + t_i - R_j q - t_j)
//                                    = w (p^T M n + n.s_j - n.q)
// with M = R_i^T R_j, s_i = R_i^T (t_i - t_j), s_j = R_j^T (t_i - t_j), using
// (R_i n_p).(R_i p) = n_p.p and (R_j n).(R_j q) = n.q. So r = a . z with a fixed per pair
// and z = (M row by row, s_i, s_j, 1) a function of the motions only: the sum of squares
// over any number of pairs is z^T A z, A = sum a a^T. Ceres then evaluates 16 residuals
// F z (F^T F = A) per pair of views instead of one per sample: the same cost and the same
// Gauss-Newton steps, in constant time however many samples an edge holds.
#include <ceres/sized_cost_function.h>

#include <Eigen/Core>
#include <algorithm>
#include <cstddef>
#include <vector>

namespace scanpipe::pair_form {

using Vector16 = Eigen::Matrix<double, 16, 1>;
using Matrix16 = Eigen::Matrix<double, 16, 16>;

// The coefficients a of one weighted pair (see above), the source's normal weighted by
// `symmetry`: r = w (symmetry R_i n_p + R_j n) . (...), so 1 is the symmetric residual, 0
// point to plane (n_p unused) and values between a blend (MultiviewOptions::final_symmetry).
Vector16 coefficients(const Eigen::Vector3d& p, const Eigen::Vector3d& np, const Eigen::Vector3d& q, const Eigen::Vector3d& n,
                      double weight, double symmetry);

// z(x_i, x_j) and, when dz is given, its derivative (16 x 12: w_i, t_i, w_j, t_j), for
// poses as angle-axis and translation.
void motion_features(const double* xi, const double* xj, Vector16& z, Eigen::Matrix<double, 16, 12>* dz);

// F with F^T F = A, for A symmetric positive semi-definite (rounding's negative
// eigenvalues taken as zero).
Matrix16 square_root(const Matrix16& A);

// sum over k < count of a_k a_k^T, where coefficient(k, a) fills a_k and returns false to
// skip k. In fixed chunks summed in order: the same bits whatever the thread count.
template <class Coefficient>
Matrix16 sum_of_outer_products(std::size_t count, const Coefficient& coefficient) {
  constexpr std::size_t chunk = 512;
  const std::size_t chunks = (count + chunk - 1) / chunk;
  std::vector<Matrix16> partial(chunks, Matrix16::Zero());
#pragma omp parallel
  {
    // A chunk's coefficients side by side (one buffer per thread), then one symmetric
    // rank-k update (a blocked product over the lower half) instead of an outer product
    // per pair.
    Eigen::Matrix<double, 16, Eigen::Dynamic> columns(16, static_cast<Eigen::Index>(chunk));
    Vector16 a;
#pragma omp for schedule(static)
    for (std::size_t c = 0; c < chunks; ++c) {
      Eigen::Index used = 0;
      for (std::size_t k = c * chunk; k < std::min(count, (c + 1) * chunk); ++k)
        if (coefficient(k, a)) columns.col(used++) = a;
      partial[c].selfadjointView<Eigen::Lower>().rankUpdate(columns.leftCols(used));
    }
  }
  Matrix16 A = Matrix16::Zero();
  for (const Matrix16& P : partial) A += P;
  return A.selfadjointView<Eigen::Lower>();
}

// The 16 residuals F z(x_i, x_j) of one set of pairs between two views; F is read at each
// evaluation, so a refresh only has to update it.
class FormCost final : public ceres::SizedCostFunction<16, 6, 6> {
 public:
  explicit FormCost(const Matrix16& F) : F_(F) {}
  bool Evaluate(double const* const* x, double* residuals, double** jacobians) const override;

 private:
  const Matrix16& F_;
};

}  // namespace scanpipe::pair_form
