// Point-to-plane ICP recovers known rigid motions of a real mesh's samples.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <limits>
#include <numbers>
#include <random>
#include <string>

#include "core/io.hpp"
#include "core/normals.hpp"
#include "core/recording.hpp"
#include "core/sampling.hpp"
#include "registration/coarse.hpp"
#include "registration/multiview.hpp"
#include "registration/registration.hpp"
#include "registration/pair_form.hpp"
#include "registration/so3.hpp"
#include "reconstruct/reconstruct.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"
#include "sim_support.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

// The closed-form derivative of m . R(w) p that the ICP costs use, against central
// differences, at rotations from none to 170 degrees.
TEST(Registration, TheRotationJacobianMatchesFiniteDifferences) {
  const Eigen::Vector3d m(0.3, -1.2, 0.7), p(40, -15, 22);
  for (const double angle : {0.0, 1e-6, 0.05, 1.0, 2.97}) {
    const Eigen::Vector3d w = angle * Eigen::Vector3d(1, 2, -0.5).normalized();
    const Eigen::RowVector3d J = so3::dot_rotated_jacobian(m, so3::rotation(w.data()), so3::right_jacobian(w.data()), p);
    for (int k = 0; k < 3; ++k) {
      const double h = 1e-6;
      Eigen::Vector3d a = w, b = w;
      a[k] += h;
      b[k] -= h;
      const double numeric = (m.dot(so3::rotation(a.data()) * p) - m.dot(so3::rotation(b.data()) * p)) / (2 * h);
      EXPECT_NEAR(J[k], numeric, 1e-5 * p.norm()) << "angle " << angle << ", component " << k;
    }
  }
}

// The pairs' cost as a 16 x 16 form (pair_form.hpp): at poses far from the identity, the
// form's residuals have the same sum of squares as the residuals summed pair by pair (for
// the symmetric residual, point to plane, and the final pass's blend of the two), and its
// Jacobian matches central differences.
TEST(Registration, ThePairFormIsTheSumOfTheSquaredResiduals) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  const auto vec = [&](double s) { return Eigen::Vector3d(s * u(rng), s * u(rng), s * u(rng)); };
  struct P {
    Eigen::Vector3d p, np, q, n;
    double w;
  };
  std::vector<P> pairs(300);
  for (auto& x : pairs) x = {vec(60), vec(1).normalized(), vec(60), vec(1).normalized(), 0.5 + 0.5 * u(rng)};
  const std::array<double, 6> xi{0.3, -0.2, 0.5, 4, -7, 2}, xj{-0.6, 0.1, 0.2, -3, 5, 9};
  for (const double symmetry : {1.0, 0.0, MultiviewOptions{}.final_symmetry}) {
    const pair_form::Matrix16 A = pair_form::sum_of_outer_products(pairs.size(), [&](std::size_t k, pair_form::Vector16& a) {
      a = pair_form::coefficients(pairs[k].p, pairs[k].np, pairs[k].q, pairs[k].n, pairs[k].w, symmetry);
      return k % 7 != 0;  // skipped pairs count for nothing
    });
    const Eigen::Matrix3d Ri = so3::rotation(xi.data()), Rj = so3::rotation(xj.data());
    const Eigen::Vector3d ti(xi[3], xi[4], xi[5]), tj(xj[3], xj[4], xj[5]);
    double direct = 0;
    for (std::size_t k = 0; k < pairs.size(); ++k) {
      if (k % 7 == 0) continue;
      const P& x = pairs[k];
      const Eigen::Vector3d m = symmetry * (Ri * x.np) + Rj * x.n;
      const double r = x.w * m.dot(Ri * x.p + ti - Rj * x.q - tj);
      direct += r * r;
    }
    const pair_form::Matrix16 F = pair_form::square_root(A);
    const pair_form::FormCost cost(F);
    const double* params[2] = {xi.data(), xj.data()};
    double r[16], Ja[96], Jb[96];
    double* jac[2] = {Ja, Jb};
    ASSERT_TRUE(cost.Evaluate(params, r, jac));
    EXPECT_NEAR(Eigen::Map<pair_form::Vector16>(r).squaredNorm(), direct, 1e-9 * direct) << "symmetry " << symmetry;
    for (int b = 0; b < 2; ++b)
      for (int c = 0; c < 6; ++c) {
        std::array<double, 6> up = b ? xj : xi, down = up;
        up[static_cast<std::size_t>(c)] += 1e-6;
        down[static_cast<std::size_t>(c)] -= 1e-6;
        double ru[16], rd[16];
        const double* pu[2] = {b ? xi.data() : up.data(), b ? up.data() : xj.data()};
        const double* pd[2] = {b ? xi.data() : down.data(), b ? down.data() : xj.data()};
        cost.Evaluate(pu, ru, nullptr);
        cost.Evaluate(pd, rd, nullptr);
        for (int k = 0; k < 16; ++k)
          EXPECT_NEAR(jac[b][6 * k + c], (ru[k] - rd[k]) / 2e-6, 1e-5 * F.norm()) << "block " << b << ", column " << c << ", residual " << k;
      }
  }
}

// The voxel reduction equals a plain one (a map of voxels, each point added in index
// order) exactly: on a sampled mesh, where the voxels are sorted as packed keys, and on a
// cloud whose voxels span too far for them (two clumps 2^40 voxels apart), sorted as records.
TEST(Registration, VoxelReductionIsTheMeanOfEachVoxel) {
  const auto plain = [](const PointCloud& c, double voxel) {
    std::map<std::array<std::int64_t, 3>, std::vector<std::size_t>> cells;
    for (std::size_t i = 0; i < c.size(); ++i) {
      std::array<std::int64_t, 3> k;
      for (int a = 0; a < 3; ++a) k[static_cast<std::size_t>(a)] = static_cast<std::int64_t>(std::floor(c.positions[i][a] / voxel));
      cells[k].push_back(i);
    }
    PointCloud out;
    for (const auto& [k, idx] : cells) {
      Eigen::Vector3d p = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::Zero();
      for (const std::size_t i : idx) p += c.positions[i], n += c.normals[i];
      out.positions.push_back(p / static_cast<double>(idx.size()));
      out.normals.push_back(n.norm() > 0 ? Eigen::Vector3d(n.normalized()) : c.normals[idx.front()]);
    }
    return out;
  };
  const PointCloud mesh = sample_mesh(read_mesh(data_file("meshes/fandisk.off")), {30000, 1, 0.0});
  PointCloud far;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  for (int i = 0; i < 4000; ++i) {
    const double offset = i % 2 ? 0x1p40 * 1e-3 : 0;
    far.positions.emplace_back(offset + 0.05 * u(rng), offset + 0.05 * u(rng), offset + 0.05 * u(rng));
    far.normals.emplace_back(0, 0, i % 3 ? 1 : -1);
  }
  const std::vector<std::pair<const PointCloud*, double>> cases{{&mesh, 0.02}, {&mesh, 0.003}, {&far, 1e-3}};
  for (const auto& [cloud, voxel] : cases) {
    const PointCloud got = voxel_reduce(*cloud, voxel);
    const PointCloud want = plain(*cloud, voxel);
    ASSERT_EQ(got.size(), want.size()) << "voxel " << voxel;
    EXPECT_LT(got.size(), cloud->size());
    for (std::size_t i = 0; i < got.size(); ++i) {
      EXPECT_EQ(got.positions[i], want.positions[i]) << i;
      EXPECT_EQ(got.normals[i], want.normals[i]) << i;
    }
  }
}

// Each level of a pyramid (built on threads of their own) is the cloud reduced by that
// level's voxel, or the cloud itself at full resolution, and each tree indexes its level.
TEST(Registration, APyramidsLevelsAreTheCloudReducedWithATreeEach) {
  const PointCloud mesh = sample_mesh(read_mesh(data_file("meshes/fandisk.off")), {20000, 1, 0.0});
  const std::vector<IcpLevel> levels{{0.03, 0.1, 5}, {0.01, 0.03, 5}, {0.004, 0.01, 5}, {0, 0.004, 5}};
  for (const std::size_t count : {levels.size(), levels.size() - 1}) {
    const std::vector<IcpLevel> used(levels.begin(), levels.begin() + static_cast<std::ptrdiff_t>(count));
    const IcpPyramid p = icp_pyramid(mesh, used);
    ASSERT_EQ(p.clouds.size(), count);
    ASSERT_EQ(p.trees.size(), count);
    for (std::size_t l = 0; l < count; ++l) {
      const PointCloud want = used[l].voxel > 0 ? voxel_reduce(mesh, used[l].voxel) : mesh;
      ASSERT_EQ(p.clouds[l].size(), want.size()) << "level " << l;
      EXPECT_EQ(p.clouds[l].positions, want.positions) << "level " << l;
      EXPECT_EQ(p.clouds[l].normals, want.normals) << "level " << l;
      ASSERT_TRUE(p.trees[l].built()) << "level " << l << ": no ray bins stand in for a tree";
      ASSERT_EQ(p.trees[l].tree().size(), want.size()) << "level " << l;
      for (std::size_t i = 0; i < want.size(); i += 97) {
        std::uint32_t j = 0;
        double d2 = 0;
        ASSERT_TRUE(p.trees[l].tree().nearest_within(want.positions[i], 1e-12, j, d2)) << "level " << l << " point " << i;
        EXPECT_EQ(p.clouds[l].positions[j], want.positions[i]);
      }
    }
    EXPECT_LT(p.clouds.front().size(), p.clouds.back().size());
  }
}

TEST(Registration, RecoversAKnownMotionOfTheFandisk) {
  const Mesh m = read_mesh(data_file("meshes/fandisk.off"));
  const PointCloud target = sample_mesh(m, {40000, 1, 0.0});
  PointCloud source = sample_mesh(m, {20000, 2, 0.0005});  // other samples, with noise
  Eigen::Isometry3d motion = Eigen::Isometry3d::Identity();
  motion.linear() = Eigen::AngleAxisd(6 * std::numbers::pi / 180, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  motion.translation() = Eigen::Vector3d(0.02, -0.015, 0.01);
  for (auto& p : source.positions) p = motion.inverse() * p;  // source = target moved away
  const IcpResult r = icp_point_to_plane(source, target);
  const Eigen::Isometry3d err = r.target_from_source * motion.inverse();
  EXPECT_LT(Eigen::AngleAxisd(err.linear()).angle() * 180 / std::numbers::pi, 0.05);
  EXPECT_LT(err.translation().norm(), 2e-4);
  EXPECT_LT(r.rms, 1e-3);
  EXPECT_GT(r.pairs, 4000u);  // of the 5000 samples at the finest level
  EXPECT_GT(r.overlap, 0.8);
}

TEST(Registration, BadInput) {
  PointCloud a, b;
  expect_error([&] { icp_point_to_plane(a, b); }, {"both clouds"});
  a.positions = {{0, 0, 0}};
  b.positions = {{0, 0, 0}};
  expect_error([&] { icp_point_to_plane(a, b); }, {"need normals"});
  a.normals = b.normals = {{0, 0, 1}};
  IcpOptions past;
  past.levels = {{0, 1, 5}};
  past.first_level = 1;
  expect_error([&] { icp_point_to_plane(a, b, past); }, {"first_level", "1 is not a level", "it has 1"});
}

namespace {
// A turntable run: the mesh seen from `n` directions around its vertical axis, each view's
// points (those facing the camera) in its own camera frame, with noise of `noise` times
// the diagonal. `truth[v]` is world_from_view.
struct Turntable {
  std::vector<PointCloud> views;
  std::vector<Eigen::Isometry3d> truth;
  double diagonal = 0;
};
Turntable turntable(const Mesh& m, int n, double noise, std::uint64_t seed) {
  Turntable t;
  const PointCloud all = sample_mesh(m, {60000, seed, 0.0});
  t.diagonal = bounding_box(all.positions).diagonal();
  const Eigen::Vector3d centre = 0.5 * (bounding_box(all.positions).min + bounding_box(all.positions).max);
  std::mt19937 rng(static_cast<unsigned>(seed));
  std::normal_distribution<double> g(0, noise * t.diagonal);
  for (int v = 0; v < n; ++v) {
    const double a = 2 * std::numbers::pi * v / n;
    // The camera 2 diagonals from the centre, looking at it, slightly from above.
    const Eigen::Vector3d eye = centre + t.diagonal * Eigen::Vector3d(2 * std::cos(a), 2 * std::sin(a), 0.8);
    const Eigen::Vector3d z = (centre - eye).normalized(), x = z.cross(Eigen::Vector3d::UnitZ()).normalized(), y = z.cross(x);
    Eigen::Isometry3d world_from_view = Eigen::Isometry3d::Identity();
    world_from_view.linear() << x, y, z;
    world_from_view.translation() = eye;
    PointCloud view;
    for (std::size_t i = 0; i < all.size(); ++i) {
      if (all.normals[i].dot((eye - all.positions[i]).normalized()) < 0.15) continue;
      const Eigen::Vector3d p = world_from_view.inverse() * all.positions[i];
      view.positions.push_back(p + Eigen::Vector3d(g(rng), g(rng), g(rng)));
      view.normals.push_back(world_from_view.linear().transpose() * all.normals[i]);
    }
    t.views.push_back(std::move(view));
    t.truth.push_back(world_from_view);
  }
  return t;
}

// A CGAL mesh (scaled to about 150 mm) on the default rig's tilted turntable, 8 stops,
// through the small camera, recorded into `dir`.
Manifest rendered_turntable(const std::string& dir, const std::string& mesh) {
  sim::Rig rig = sim::load_rig(sim::default_rig_path());
  set_camera(rig, 640, 512, 1500);
  rig.scene.mesh = data_file(mesh);
  rig.scene.scale = 100;
  sim::set_turntable_run(rig, 8);
  return sim::render_recording(sim::Renderer(rig, sim::load_scene(rig)), dir);
}

// Each prior off by 2-5 degrees and 1-2% of the diagonal; view 0's exact (it is held).
std::vector<Eigen::Isometry3d> perturbed(const Turntable& t, std::uint64_t seed) {
  std::mt19937 rng(static_cast<unsigned>(seed));
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Eigen::Isometry3d> priors = t.truth;
  for (std::size_t v = 1; v < priors.size(); ++v) {
    const Eigen::Vector3d axis = Eigen::Vector3d(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5).normalized();
    const Eigen::Vector3d dir = Eigen::Vector3d(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5).normalized();
    Eigen::Isometry3d off = Eigen::Isometry3d::Identity();
    off.linear() = Eigen::AngleAxisd((2 + 3 * u(rng)) * std::numbers::pi / 180, axis).toRotationMatrix();
    off.translation() = (0.01 + 0.01 * u(rng)) * t.diagonal * dir;
    // About the view's own points: the error a turntable prior makes.
    priors[v] = off * priors[v];
  }
  return priors;
}
}  // namespace

TEST(Multiview, EightViewsOfTheFandiskFromAnOffPrior) {
  const Mesh m = read_mesh(data_file("meshes/fandisk.off"));
  const Turntable t = turntable(m, 8, 0.0005, 3);
  const MultiviewResult r = register_views(t.views, perturbed(t, 5));
  ASSERT_EQ(r.poses.size(), 8u);
  double worst_deg = 0, worst_t = 0, mean_deg = 0;
  for (std::size_t v = 1; v < 8; ++v) {
    const double deg = rotation_between_deg(t.truth[v], r.poses[v].world_from_view);
    worst_deg = std::max(worst_deg, deg);
    mean_deg += deg / 7;
    // Translation where it matters: how far the view's own points land from where they belong.
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (const auto& p : t.views[v].positions) c += p / static_cast<double>(t.views[v].size());
    worst_t = std::max(worst_t, (r.poses[v].world_from_view * c - t.truth[v] * c).norm() / t.diagonal);
    EXPECT_GT(r.poses[v].rotation_sigma_deg, 0) << "view " << v << " has no uncertainty";
    if (std::getenv("SCANPIPE_DEBUG"))
      std::printf("view %zu: %.4f deg, %.5f%% (sigma %.4f deg, %.3g)\n", v, deg, 100 * (r.poses[v].world_from_view * c - t.truth[v] * c).norm() / t.diagonal,
                  r.poses[v].rotation_sigma_deg, r.poses[v].translation_sigma);
  }
  std::printf("fandisk, 8 views, 0.05%% noise: mean %.4f deg, worst %.4f deg, worst translation %.5f%% of the diagonal, %.2f s\n", mean_deg,
              worst_deg, 100 * worst_t, r.seconds);
  // Measured: mean 0.0079 deg, worst 0.0114 deg, worst 0.019% of the diagonal. The issue's
  // target (0.01 deg mean, 0.005% of the diagonal) holds for the mean here, not for the
  // translation.
  EXPECT_LT(mean_deg, 0.025);
  EXPECT_LT(worst_deg, 0.05);
  EXPECT_LT(worst_t, 0.001);
  std::size_t accepted = 0;
  for (const auto& p : r.pairs) {
    accepted += p.accepted;
    if (std::getenv("SCANPIPE_DEBUG"))
      std::printf("pair %zu-%zu: prior overlap %.2f, %s %s, rms %.3g final %.3g, correction %.3f deg\n", p.source, p.target, p.prior_overlap,
                  p.accepted ? "accepted" : "refused", p.why.c_str(), p.rms, p.final_rms, p.correction_deg);
  }
  EXPECT_GE(accepted, 8u) << "the ring at least (with the loop closure)";
}

// A set at once: only the pairs that place the views (a spanning tree from the held one)
// are aligned from the priors; the others start where those put their views, at the finest
// ICP level, and pass or fail the same tests. The joint refinement starts from the tree, so
// its poses are the same as with every pair aligned from the priors.
TEST(Multiview, PairsOffTheTreeAreCheckedWhereThePlacementPutsThem) {
  const Turntable t = turntable(read_mesh(data_file("meshes/fandisk.off")), 8, 0.0005, 3);
  const auto priors = perturbed(t, 5);
  MultiviewOptions placement;
  placement.candidate_share = 1;  // every overlapping pair: most of them off the tree
  MultiviewOptions from_priors = placement;
  from_priors.check_from_placement = false;
  const MultiviewResult a = register_views(t.views, priors, placement), b = register_views(t.views, priors, from_priors);
  ASSERT_EQ(a.pairs.size(), b.pairs.size());
  std::size_t checked = 0;
  int iterations_checked = 0, iterations_from_priors = 0;
  for (std::size_t k = 0; k < a.pairs.size(); ++k) {
    const PairReport &p = a.pairs[k], &q = b.pairs[k];
    ASSERT_EQ(p.source, q.source);
    ASSERT_EQ(p.target, q.target);
    EXPECT_EQ(p.accepted, q.accepted) << "pair " << p.source << "-" << p.target << ": " << p.why << " / " << q.why;
    EXPECT_FALSE(q.from_placement);
    if (!p.from_placement) {
      EXPECT_EQ(p.icp_iterations, q.icp_iterations) << "a pair of the tree is aligned from the priors as before";
      continue;
    }
    ++checked;
    iterations_checked += p.icp_iterations;
    iterations_from_priors += q.icp_iterations;
    EXPECT_NEAR(p.overlap, q.overlap, 0.02) << "pair " << p.source << "-" << p.target;
    EXPECT_NEAR(p.rms, q.rms, 0.05 * q.rms) << "pair " << p.source << "-" << p.target;
  }
  std::printf("fandisk, 8 views, every overlapping pair: %zu of %zu checked from the placement, %d ICP iterations against %d from the priors\n",
              checked, a.pairs.size(), iterations_checked, iterations_from_priors);
  EXPECT_EQ(checked + 7, a.pairs.size()) << "seven pairs place the other seven views";
  EXPECT_LT(3 * iterations_checked, iterations_from_priors);
  for (std::size_t v = 0; v < 8; ++v) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (const auto& x : t.views[v].positions) c += x / static_cast<double>(t.views[v].size());
    EXPECT_LT(rotation_between_deg(a.poses[v].world_from_view, b.poses[v].world_from_view), 1e-6) << "view " << v;
    EXPECT_LT((a.poses[v].world_from_view * c - b.poses[v].world_from_view * c).norm(), 1e-8 * t.diagonal) << "view " << v;
  }
}

// The final pass over more samples: with noisy views, the converged poses' error is mostly
// the noise their samples carry, and a last few refreshes with 20,000 samples per edge
// average it down. Over three sets of noise and priors (one set alone moves by a third); these
// views are samples of the mesh (fewer points than rendered ones), so the gain is smaller.
TEST(Multiview, TheFinalPassOverMoreSamplesAveragesTheNoiseDown) {
  const Mesh m = read_mesh(data_file("meshes/fandisk.off"));
  // Every pair: these views are small (60,000 points sampled on the whole part), and over
  // the default candidates alone the gain was 3% (0.0100 against 0.0103 deg).
  MultiviewOptions every;
  every.candidate_share = 1;
  MultiviewOptions no_final = every;
  no_final.final_samples = 0;
  double with = 0, without = 0;
  for (std::uint64_t seed = 0; seed < 3; ++seed) {
    const Turntable t = turntable(m, 8, 0.0005, 11 + seed);
    const auto priors = perturbed(t, 21 + seed);
    const MultiviewResult a = register_views(t.views, priors, every), b = register_views(t.views, priors, no_final);
    EXPECT_GE(a.joint_refreshes, b.joint_refreshes + 1) << "the final refreshes come after the others";
    EXPECT_LE(a.joint_refreshes, b.joint_refreshes + MultiviewOptions{}.final_refreshes);
    EXPECT_GT(a.final_seconds, 0);
    EXPECT_LT(a.final_seconds, a.joint_seconds) << "the final pass is a part of the joint refinement";
    EXPECT_EQ(b.final_seconds, 0) << "no final pass ran";
    for (std::size_t v = 1; v < 8; ++v) {
      with += rotation_between_deg(t.truth[v], a.poses[v].world_from_view) / 21;
      without += rotation_between_deg(t.truth[v], b.poses[v].world_from_view) / 21;
    }
  }
  std::printf("fandisk, 8 views, 0.05%% noise, 3 seeds: mean %.4f deg with the final pass, %.4f without\n", with, without);
  EXPECT_LT(with, 0.95 * without);  // measured 0.0107 against 0.0122 (rendered views: docs/registration.md)
}

// The candidates: each view's largest prior overlaps, up to half the other views (on a
// turntable of 8, the ring and the skip-one pairs), not every overlapping pair; a share of
// 1 keeps every pair, and a share out of (0, 1] is an error that names it.
TEST(Multiview, CandidatesAreEachViewsLargestOverlapsUpToTheShare) {
  const Turntable t = turntable(read_mesh(data_file("meshes/fandisk.off")), 8, 0.0005, 3);
  const auto priors = perturbed(t, 5);
  MultiviewOptions every;
  every.candidate_share = 1;
  every.final_samples = 0;
  MultiviewOptions half = every;
  half.candidate_share = 0.5;
  const MultiviewResult a = register_views(t.views, priors, half), b = register_views(t.views, priors, every);
  const auto has = [](const MultiviewResult& r, std::size_t i, std::size_t j) {
    return std::any_of(r.pairs.begin(), r.pairs.end(), [&](const PairReport& p) { return std::minmax(p.source, p.target) == std::minmax(i, j); });
  };
  std::printf("candidates: %zu of a half share, %zu of every pair\n", a.pairs.size(), b.pairs.size());
  // Each view's 4 largest prior overlaps (a half of 7, rounded up) among every pair's, and
  // no pair that is not among either of its views'.
  std::vector<std::vector<std::pair<double, std::size_t>>> by_view(8);
  for (std::size_t k = 0; k < b.pairs.size(); ++k)
    for (const std::size_t v : {b.pairs[k].source, b.pairs[k].target}) by_view[v].emplace_back(-b.pairs[k].prior_overlap, k);
  std::vector<char> top(b.pairs.size(), 0);
  for (auto& mine : by_view) {
    std::sort(mine.begin(), mine.end());
    for (std::size_t i = 0; i < std::min<std::size_t>(4, mine.size()); ++i) top[mine[i].second] = 1;
  }
  for (std::size_t k = 0; k < b.pairs.size(); ++k)
    EXPECT_EQ(has(a, b.pairs[k].source, b.pairs[k].target), top[k] == 1) << "pair " << b.pairs[k].source << "-" << b.pairs[k].target;
  for (std::size_t v = 0; v < 8; ++v) EXPECT_TRUE(has(a, v, (v + 1) % 8)) << "ring pair " << v;
  EXPECT_LT(a.pairs.size(), b.pairs.size());
  EXPECT_TRUE(std::any_of(b.pairs.begin(), b.pairs.end(), [](const PairReport& p) { return (p.target + 8 - p.source) % 8 == 4; }))
      << "every pair: the views opposite each other overlap too (seen from above)";
  for (const double bad : {0.0, 1.5}) {
    MultiviewOptions o;
    o.candidate_share = bad;
    expect_error([&] { register_views(t.views, priors, o); }, {"candidate_share"});
  }
  for (const double bad : {-0.25, 1.5}) {
    MultiviewOptions o;
    o.final_symmetry = bad;
    expect_error([&] { register_views(t.views, priors, o); }, {"final_symmetry", "[0, 1]"});
  }
}

// The poses' uncertainty. A view's point noise enters every residual the point is in (to
// each neighbour, both ways), so the information counted as from independent residuals
// gives a 1-sigma below the errors; the residuals grouped by cell (the sandwich,
// MultiviewOptions::uncertainty_cell) count that noise once. Each view's error over its
// 1-sigma, mean over the free views and 3 sets of noise and priors: a calibrated normal
// error gives 0.8 (one axis) to 1.6 (three alike).
TEST(Multiview, TheUncertaintyCountsEachPointsNoiseOnceOverItsResiduals) {
  const Mesh m = read_mesh(data_file("meshes/fandisk.off"));
  MultiviewOptions independent;
  independent.uncertainty_cell = 0;
  double sandwich_ratio = 0, independent_ratio = 0, sandwich_sigma = 0, independent_sigma = 0;
  for (std::uint64_t seed = 0; seed < 3; ++seed) {
    const Turntable t = turntable(m, 8, 0.0005, 40 + seed);
    const auto priors = perturbed(t, 50 + seed);
    const MultiviewResult a = register_views(t.views, priors), b = register_views(t.views, priors, independent);
    for (std::size_t v = 1; v < 8; ++v) {
      const double deg = rotation_between_deg(t.truth[v], a.poses[v].world_from_view);
      ASSERT_GT(a.poses[v].rotation_sigma_deg, 0) << "view " << v;
      ASSERT_GT(b.poses[v].rotation_sigma_deg, 0) << "view " << v;
      sandwich_ratio += deg / a.poses[v].rotation_sigma_deg / 21;
      independent_ratio += rotation_between_deg(t.truth[v], b.poses[v].world_from_view) / b.poses[v].rotation_sigma_deg / 21;
      sandwich_sigma += a.poses[v].rotation_sigma_deg / 21;
      independent_sigma += b.poses[v].rotation_sigma_deg / 21;
    }
  }
  std::printf("fandisk, 8 views, 0.05%% noise: error over 1-sigma %.2f grouped by cell (sigma %.4f deg), %.2f as independent (%.4f deg)\n",
              sandwich_ratio, sandwich_sigma, independent_ratio, independent_sigma);
  EXPECT_GT(sandwich_sigma, 1.2 * independent_sigma);
  EXPECT_LT(sandwich_ratio, 0.8 * independent_ratio);
  for (const double bad : {-0.01, 1.5, std::numeric_limits<double>::quiet_NaN()}) {
    MultiviewOptions o;
    o.uncertainty_cell = bad;
    const Turntable t = turntable(m, 3, 0.0005, 40);
    expect_error([&] { register_views(t.views, t.truth, o); }, {"uncertainty_cell", "[0, 1]"});
  }
}

// A mesh rendered on the default rig's tilted table through the small camera, 8 stops,
// each view decoded: the views with their pixels, their true poses and diagonal.
struct DecodedTurntable {
  std::vector<PointCloud> views;
  std::vector<Eigen::Isometry3d> truth;
  double diagonal = 0;
};
DecodedTurntable decoded_turntable(const Scratch& s, const std::string& mesh) {
  const Manifest m = rendered_turntable(s.path("rec"), mesh);
  DecodedTurntable d;
  for (std::size_t v = 0; v < m.views.size(); ++v) {
    d.views.push_back(reconstruct_view(s.path("rec"), v));
    d.truth.emplace_back(Eigen::Isometry3d(m.views[v].pose).inverse());
    d.diagonal = std::max(d.diagonal, bounding_box(d.views.back().positions).diagonal());
  }
  return d;
}

// One set of the bench's: 0.05% noise added per axis, the window normals estimated after
// it, each prior but view 0's off by 2-5 degrees and 1-2% of the diagonal.
void noisy_decoded_set(const DecodedTurntable& d, unsigned seed, std::vector<PointCloud>& views, std::vector<Eigen::Isometry3d>& priors) {
  std::mt19937 rng(17 + 101 * seed);
  std::normal_distribution<double> g(0, 0.0005 * d.diagonal);
  std::uniform_real_distribution<double> u(-1, 1);
  views = d.views;
  priors.clear();
  for (std::size_t v = 0; v < views.size(); ++v) {
    for (auto& p : views[v].positions) p += Eigen::Vector3d(g(rng), g(rng), g(rng));
    NormalOptions no;
    no.viewpoint = Eigen::Vector3d::Zero();
    no.grid_radius = -1;
    estimate_normals(views[v], no);
    Eigen::Isometry3d off = Eigen::Isometry3d::Identity();
    if (v) {
      off.linear() = Eigen::AngleAxisd((3.5 + 1.5 * u(rng)) * std::numbers::pi / 180, Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized()).toRotationMatrix();
      off.translation() = (0.015 + 0.005 * u(rng)) * d.diagonal * Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
    }
    priors.push_back(off * d.truth[v]);
  }
}

// A pyramid told where its cloud was seen from searches its full level on the ray bins:
// pairwise ICP between two neighbouring decoded views of the fandisk ends at the very
// motion it reaches on the full level's tree, and that tree was never built.
TEST(Registration, APyramidOnItsCamerasRaysAlignsAsOnItsTreeWithNoTreeBuilt) {
  Scratch s;
  const DecodedTurntable d = decoded_turntable(s, "meshes/fandisk.off");
  std::vector<PointCloud> views;
  std::vector<Eigen::Isometry3d> priors;
  noisy_decoded_set(d, 0, views, priors);
  const auto in_world = [&](std::size_t v, const Eigen::Isometry3d& pose) {
    PointCloud c = views[v];
    for (auto& p : c.positions) p = pose * p;
    for (auto& n : c.normals) n = pose.linear() * n;
    return c;
  };
  const std::vector<IcpLevel> levels = default_levels(d.diagonal);
  const IcpPyramid source = icp_pyramid(in_world(1, priors[1]), levels);
  const IcpPyramid on_tree = icp_pyramid(in_world(0, d.truth[0]), levels);
  const IcpPyramid on_rays = icp_pyramid(in_world(0, d.truth[0]), levels, {d.truth[0].inverse(), ray_pitch(views[0])});
  ASSERT_FALSE(on_rays.finest_bins.empty());
  EXPECT_TRUE(on_tree.finest_bins.empty());
  EXPECT_FALSE(on_rays.trees.back().built());
  const IcpResult a = icp_point_to_plane(source, on_tree, {}), b = icp_point_to_plane(source, on_rays, {});
  EXPECT_FALSE(on_rays.trees.back().built()) << "a search the bins could not answer";
  for (std::size_t l = 0; l + 1 < levels.size(); ++l) EXPECT_TRUE(on_rays.trees[l].built()) << "level " << l;
  EXPECT_TRUE(a.target_from_source.isApprox(b.target_from_source, 0)) << "the same pairs give the same motion";
  EXPECT_EQ(a.rms, b.rms);
  EXPECT_EQ(a.pairs, b.pairs);
  EXPECT_LT(rotation_between_deg(b.target_from_source * priors[1], d.truth[1]), 0.1);
}

// Each free view's `error(v, pose)`, mean over the free views and 3 sets of noise and
// priors (noisy_decoded_set), registered with the options `a` and with `b`: {a's, b's}.
template <class ViewError>
std::pair<double, double> mean_errors_both_ways(const DecodedTurntable& d, const MultiviewOptions& a, const MultiviewOptions& b,
                                                ViewError error) {
  double mean_a = 0, mean_b = 0;
  const double draws = 3.0 * static_cast<double>(d.views.size() - 1);
  for (unsigned seed = 0; seed < 3; ++seed) {
    std::vector<PointCloud> views;
    std::vector<Eigen::Isometry3d> priors;
    noisy_decoded_set(d, seed, views, priors);
    const MultiviewResult ra = register_views(views, priors, a), rb = register_views(views, priors, b);
    for (std::size_t v = 1; v < views.size(); ++v) {
      mean_a += error(v, ra.poses[v].world_from_view) / draws;
      mean_b += error(v, rb.poses[v].world_from_view) / draws;
    }
  }
  return {mean_a, mean_b};
}

// Organized views registered by their points projected onto their window planes (off the
// creases), against the points as decoded: the bunny's decoded turntable, over 3 sets of
// noise and priors. The final pass keeps its pairs to crease points in both, so that the
// difference is the projection's alone.
TEST(Multiview, ViewsOnTheirWindowPlanesRegisterNearerTheTruth) {
  Scratch s;
  const DecodedTurntable d = decoded_turntable(s, "meshes/bunny00.off");
  MultiviewOptions projected, unprojected;
  projected.final_crease_turn_deg = unprojected.final_crease_turn_deg = 0;
  unprojected.window_plane_turn_deg = 0;
  const auto [projected_deg, unprojected_deg] = mean_errors_both_ways(
      d, projected, unprojected, [&](std::size_t v, const Eigen::Isometry3d& pose) { return rotation_between_deg(d.truth[v], pose); });
  std::printf("bunny, 8 rendered views, 0.05%% noise: mean %.4f deg on the window planes, %.4f as decoded\n", projected_deg, unprojected_deg);
  EXPECT_LT(projected_deg, 0.85 * unprojected_deg);
  for (const double bad : {-1.0, 90.0}) {
    MultiviewOptions o;
    o.window_plane_turn_deg = bad;
    expect_error([&] { register_views(d.views, d.truth, o); }, {"window_plane_turn_deg"});
  }
}

// The final pass without its pairs to crease points (MultiviewOptions::final_crease_turn_deg),
// against them kept: fandisk's decoded turntable, whose sharp creases hold the views'
// translations off, over 3 sets of noise and priors. Each view's translation error at its
// centroid, mean over the free views.
TEST(Multiview, TheFinalPassWithoutCreasePairsPlacesTheViewsNearer) {
  Scratch s;
  const DecodedTurntable d = decoded_turntable(s, "meshes/fandisk.off");
  MultiviewOptions kept;
  kept.final_crease_turn_deg = 0;
  const auto [left_out, with_crease] = mean_errors_both_ways(d, MultiviewOptions{}, kept, [&](std::size_t v, const Eigen::Isometry3d& pose) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (const auto& p : d.views[v].positions) c += p / static_cast<double>(d.views[v].size());
    return (pose * c - d.truth[v] * c).norm() / d.diagonal;
  });
  std::printf("fandisk, 8 rendered views, 0.05%% noise: mean translation %.4f%% of the diagonal without the crease pairs, %.4f%% with\n",
              100 * left_out, 100 * with_crease);
  EXPECT_LT(left_out, 0.85 * with_crease);
  for (const double bad : {-1.0, 90.0}) {
    MultiviewOptions o;
    o.final_crease_turn_deg = bad;
    expect_error([&] { register_views(d.views, d.truth, o); }, {"final_crease_turn_deg"});
  }
}

// A final pass of one refresh searches its samples once, untracked, on the views' ray bins
// (the k-d tree only where they cannot answer): fandisk's decoded turntable, over 3 sets of
// noise and priors, comes out nearer the truth in rotation than with no final pass.
TEST(Multiview, AFinalPassOfOneRefreshSearchedOnceHoldsTheNoiseDownToo) {
  Scratch s;
  const DecodedTurntable d = decoded_turntable(s, "meshes/fandisk.off");
  MultiviewOptions once, none;
  once.final_refreshes = 1;
  none.final_samples = 0;
  const auto [once_deg, none_deg] = mean_errors_both_ways(
      d, once, none, [&](std::size_t v, const Eigen::Isometry3d& pose) { return rotation_between_deg(d.truth[v], pose); });
  std::printf("fandisk, 8 rendered views, 0.05%% noise: mean %.4f deg with one final refresh, %.4f with no final pass\n", once_deg, none_deg);
  EXPECT_LT(once_deg, 0.95 * none_deg);  // measured 0.0088 against 0.0104
}

// Pairs across a sharp crease: a sample on one face next to it finds its nearest point on
// the other face, where the residual keeps one sign instead of cancelling, and the views
// slide along the crease. With pair_normal_agreement_deg such a sample takes the nearest
// point whose normal agrees with its own. Noise-free samples of fandisk with the mesh's
// normals: the crease is all that holds the poses off the truth.
TEST(Multiview, PairsWhoseNormalsAgreeHoldViewsFromSlidingAlongACrease) {
  const Turntable t = turntable(read_mesh(data_file("meshes/fandisk.off")), 8, 0.0, 3);
  const auto priors = perturbed(t, 5);
  MultiviewOptions agreeing;
  agreeing.pair_normal_agreement_deg = 20;
  const MultiviewResult a = register_views(t.views, priors, agreeing), b = register_views(t.views, priors);
  const auto translation = [&](const MultiviewResult& r) {
    double sum = 0;
    for (std::size_t v = 1; v < 8; ++v) {
      Eigen::Vector3d c = Eigen::Vector3d::Zero();
      for (const auto& p : t.views[v].positions) c += p / static_cast<double>(t.views[v].size());
      sum += (r.poses[v].world_from_view * c - t.truth[v] * c).norm() / t.diagonal / 7;
    }
    return sum;
  };
  const double with = translation(a), without = translation(b);
  std::printf("fandisk, 8 noise-free views: mean translation %.5f%% of the diagonal with agreeing pairs, %.5f%% with the nearest\n", 100 * with,
              100 * without);
  EXPECT_LT(with, 0.5 * without);
  for (const double bad : {-1.0, 91.0, std::numeric_limits<double>::quiet_NaN()}) {
    MultiviewOptions o;
    o.pair_normal_agreement_deg = bad;
    expect_error([&] { register_views(t.views, priors, o); }, {"pair_normal_agreement_deg", "0 to 90"});
  }
}

// Anderson acceleration of the joint refreshes: on noisy views (0.2% of the diagonal, where
// the plain refreshes creep) 10 accelerated refreshes end at poses as good as the plain
// iteration's 24. With the default cap the refreshes end at the noise floor, before it.
TEST(Multiview, AcceleratedRefreshesEndSoonerAtPosesAsGood) {
  const Mesh m = read_mesh(data_file("meshes/fandisk.off"));
  const Turntable t = turntable(m, 8, 0.002, 7);
  const auto priors = perturbed(t, 8);
  MultiviewOptions plain, accelerated;
  plain.global_acceleration = 0;
  plain.global_iterations = 24;
  accelerated.global_iterations = 10;
  const MultiviewResult a = register_views(t.views, priors, plain), b = register_views(t.views, priors, accelerated);
  const auto mean_error = [&](const MultiviewResult& r) {
    double mean = 0;
    for (std::size_t v = 1; v < 8; ++v) mean += rotation_between_deg(t.truth[v], r.poses[v].world_from_view) / 7;
    return mean;
  };
  std::printf("fandisk, 8 views, 0.2%% noise: plain %d refreshes, mean %.4f deg; accelerated %d refreshes, mean %.4f deg\n", a.joint_refreshes,
              mean_error(a), b.joint_refreshes, mean_error(b));
  EXPECT_LT(b.joint_refreshes, a.joint_refreshes);
  EXPECT_LT(mean_error(b), 1.25 * mean_error(a) + 0.002);
  const MultiviewResult d = register_views(t.views, priors);
  std::printf("with the default cap: %d refreshes, converged %d, mean %.4f deg\n", d.joint_refreshes, int(d.joint_converged), mean_error(d));
  EXPECT_TRUE(d.joint_converged) << "at the noise floor, within the default cap";
  EXPECT_LT(mean_error(d), 1.25 * mean_error(a) + 0.002);
  // Capped short of convergence, the result says so.
  MultiviewOptions capped;
  capped.global_iterations = 2;
  capped.final_samples = 0;
  const MultiviewResult c = register_views(t.views, priors, capped);
  EXPECT_EQ(c.joint_refreshes, 2);
  EXPECT_FALSE(c.joint_converged) << "two refreshes from the pairs' motions do not converge at 0.2% noise";
}

TEST(Multiview, ViewsRefinedBetweenArrivalsLeaveTheEndFewerRefreshes) {
  // A scan refines the views so far while the next is captured (refine_so_far); after the
  // last view the joint refinement then converges in fewer refreshes than from the pairs'
  // motions alone, and ends as near the truth.
  const Turntable t = turntable(read_mesh(data_file("meshes/fandisk.off")), 6, 0.0005, 3);
  const std::vector<Eigen::Isometry3d> priors = perturbed(t, 7);
  const RegistrationFrame frame = registration_frame(t.views[0], priors[0]);
  MultiviewOptions o;
  o.final_samples = 0;  // as in a scan (its refreshes would be one more)
  IncrementalRegistration cold(o, frame), warm(o, frame);
  for (std::size_t v = 0; v < t.views.size(); ++v) {
    cold.add(t.views[v], priors[v]);
    warm.add(t.views[v], priors[v]);
    if (v + 1 < t.views.size()) warm.refine_so_far();
  }
  const MultiviewResult a = cold.finish(), b = warm.finish();
  double mean_cold = 0, mean_warm = 0;
  for (std::size_t v = 1; v < t.views.size(); ++v) {
    mean_cold += rotation_between_deg(t.truth[v], a.poses[v].world_from_view) / 5;
    mean_warm += rotation_between_deg(t.truth[v], b.poses[v].world_from_view) / 5;
  }
  std::printf("refined between arrivals: %d refreshes at the end, mean %.4f deg; from the pairs alone %d, mean %.4f deg\n", b.joint_refreshes,
              mean_warm, a.joint_refreshes, mean_cold);
  EXPECT_TRUE(a.joint_converged && b.joint_converged);
  EXPECT_GT(a.joint_refreshes, b.joint_refreshes);
  EXPECT_LT(mean_warm, 1.25 * mean_cold + 0.002);
}

TEST(Multiview, ViewsRegisteredAsTheyArriveEndWhereTheWholeSetDoes) {
  // A scan registers each view as it comes; over the same views, priors and frame the
  // result is the whole set's. From the first view's frame alone it is near it.
  const Turntable t = turntable(read_mesh(data_file("meshes/fandisk.off")), 6, 0.0005, 3);
  const std::vector<Eigen::Isometry3d> priors = perturbed(t, 7);
  const MultiviewResult whole = register_views(t.views, priors);
  IncrementalRegistration same(MultiviewOptions{}, registration_frame(t.views, priors));
  IncrementalRegistration first(MultiviewOptions{}, registration_frame(t.views[0], priors[0]));
  for (std::size_t v = 0; v < t.views.size(); ++v) {
    same.add(t.views[v], priors[v]);
    first.add(t.views[v], priors[v]);
  }
  EXPECT_EQ(same.views(), t.views.size());
  const MultiviewResult a = same.finish(), b = first.finish();
  ASSERT_EQ(a.pairs.size(), whole.pairs.size());
  double worst_same = 0, worst_first = 0;
  for (std::size_t v = 1; v < t.views.size(); ++v) {
    worst_same = std::max(worst_same, rotation_between_deg(whole.poses[v].world_from_view, a.poses[v].world_from_view));
    worst_first = std::max(worst_first, rotation_between_deg(t.truth[v], b.poses[v].world_from_view));
  }
  std::printf("as they arrive: %.2g deg from the whole set's poses (same frame); from the first view's frame %.4f deg from the truth; "
              "%.2f of %.2f s spent as the views came\n",
              worst_same, worst_first, b.incremental_seconds, b.seconds);
  EXPECT_LT(worst_same, 1e-9);
  EXPECT_LT(worst_first, 0.05);
  EXPECT_GT(b.incremental_seconds, 0);
  PointCloud bare = t.views[1];
  bare.normals.clear();
  expect_error([&] { first.add(bare, priors[1]); }, {"view 6", "normals"});
  expect_error([] { IncrementalRegistration(MultiviewOptions{}, RegistrationFrame{}); }, {"diagonal"});
}

TEST(Multiview, AViewThatCannotBePlacedIsNamedWithItsPairs) {
  const Mesh m = read_mesh(data_file("meshes/fandisk.off"));
  Turntable t = turntable(m, 4, 0.0005, 4);
  auto priors = perturbed(t, 6);
  // View 2's prior sends it two diagonals away: no pair reaches it.
  priors[2].translation() += Eigen::Vector3d(2 * t.diagonal, 0, 0);
  expect_error([&] { register_views(t.views, priors); }, {"view 2", "cannot be placed"});
  expect_error([&] { register_views({t.views[0]}, {priors[0]}); }, {"at least two"});
}

namespace {
// Every view's pose relative to view 0: what priors from view 0's frame should be.
Eigen::Isometry3d relative_truth(const Turntable& t, std::size_t v) { return t.truth[0].inverse() * t.truth[v]; }
}  // namespace

TEST(Coarse, FpfhOfAPlaneIsTheSameEverywhere) {
  // On a plane every pair has parallel normals in the plane: one bin per histogram.
  PointCloud plane;
  for (int i = 0; i < 30; ++i)
    for (int j = 0; j < 30; ++j) {
      plane.positions.emplace_back(i, j, 0);
      plane.normals.emplace_back(0, 0, 1);
    }
  const std::vector<Fpfh> f = fpfh_features(plane, 3.5);
  ASSERT_EQ(f.size(), 900u);
  for (std::size_t part = 0; part < 3; ++part) {
    float sum = 0, peak = 0;
    for (std::size_t b = 0; b < 11; ++b) {
      sum += f[465][11 * part + b];
      peak = std::max(peak, f[465][11 * part + b]);
    }
    EXPECT_NEAR(sum, 100, 1e-3);
    EXPECT_NEAR(peak, 100, 1e-3) << "histogram " << part;
  }
  for (std::size_t b = 0; b < 33; ++b) EXPECT_NEAR(f[465][b], f[100][b], 1e-3);
  PointCloud bare;
  bare.positions = {{0, 0, 0}};
  expect_error([&] { fpfh_features(bare, 1); }, {"normals"});
}

TEST(Coarse, PlacesEveryViewOfTheFandiskAndTheBunnyWithNoPrior) {
  for (const char* mesh : {"meshes/fandisk.off", "meshes/bunny00.off"}) {
    const Turntable t = turntable(read_mesh(data_file(mesh)), 8, 0.0005, 3);
    const CoarsePriors c = coarse_priors(t.views);
    std::size_t neighbours = 0, placed = 0;
    for (const auto& p : c.pairs) {
      if ((p.source + 1) % 8 != p.target) continue;
      ++neighbours;
      // A neighbouring pair either lands near the truth or says why not: never a quiet miss.
      const Eigen::Isometry3d truth = t.truth[p.target].inverse() * t.truth[p.source];
      if (p.accepted) {
        ++placed;
        EXPECT_LT(rotation_between_deg(truth, p.target_from_source), 0.5) << mesh << " pair " << p.source;
        std::printf("pair %zu-%zu: %zu matches, %zu inliers, features %.2f deg off, after ICP %.3f\n", p.source, p.target, p.coarse.matches,
                    p.coarse.inliers, rotation_between_deg(truth, p.coarse.target_from_source), rotation_between_deg(truth, p.target_from_source));
      } else {
        EXPECT_FALSE(p.why.empty());
      }
    }
    EXPECT_EQ(neighbours, 8u);
    EXPECT_GE(placed, 8u) << mesh << ": every neighbouring pair";
    // Chained and refined by ICP, the priors are within reach of the joint refinement.
    double worst = 0;
    for (std::size_t v = 1; v < 8; ++v) worst = std::max(worst, rotation_between_deg(relative_truth(t, v), c.world_from_view[v]));
    std::printf("%s: no-prior chain worst %.3f deg, %.2f s\n", mesh, worst, c.seconds);
    EXPECT_LT(worst, 0.5) << mesh;
    if (std::string(mesh) != "meshes/fandisk.off") continue;  // once is enough for the joint step (it has tests of its own)
    const MultiviewResult r = register_views(t.views, c.world_from_view);
    double mean = 0;
    for (std::size_t v = 1; v < 8; ++v) mean += rotation_between_deg(relative_truth(t, v), r.poses[v].world_from_view) / 7;
    std::printf("%s: then registered, mean %.4f deg\n", mesh, mean);
    EXPECT_LT(mean, 0.05) << mesh;
  }
}

TEST(Coarse, UnrelatedViewsAreRefusedWithTheReason) {
  // A fandisk view against a view of the bunny: no motion maps one onto the other.
  const Turntable a = turntable(read_mesh(data_file("meshes/fandisk.off")), 8, 0.0005, 3);
  const Turntable b = turntable(read_mesh(data_file("meshes/bunny00.off")), 8, 0.0005, 3);
  const CoarseResult r = align_without_prior(a.views[0], b.views[0]);
  EXPECT_FALSE(r.accepted());
  EXPECT_FALSE(r.why.empty());
  std::printf("fandisk against bunny: %zu matches, %zu inliers, overlap %.2f: %s\n", r.matches, r.inliers, r.overlap, r.why.c_str());
  expect_error([&] { coarse_priors({a.views[0], b.views[0], a.views[1]}, {}, 1); }, {"view 1", "cannot be placed", "pair (0, 1)"});
}

TEST(Coarse, ASymmetricPartIsRefusedOrPlacedUpToItsSymmetry) {
  // The pinion (a gear of ten teeth) matches itself under turns of 36 degrees about its
  // axis. Some pairs are refused as ambiguous; one a turn of a tooth away can overlap more
  // than the truth and explain more matches, so data alone cannot refuse it: what is
  // accepted is right up to the part's own symmetry, and such parts need the rig's prior.
  const Turntable t = turntable(read_mesh(data_file("meshes/pinion.off")), 8, 0.0005, 3);
  const std::vector<CoarsePairReport> pairs = match_neighbours(t.views, {}, 1);
  std::size_t ambiguous = 0, right = 0, symmetric = 0;
  for (const auto& p : pairs) {
    ambiguous += p.why.find("ambiguous") != std::string::npos;
    if (!p.accepted) continue;
    const double off = rotation_between_deg(t.truth[p.target].inverse() * t.truth[p.source], p.target_from_source);
    const double teeth = off / 36;
    EXPECT_LT(std::abs(teeth - std::round(teeth)) * 36, 1.5) << "pair " << p.source << "-" << p.target << " is " << off << " deg off";
    (off < 1.5 ? right : symmetric) += 1;
  }
  std::printf("pinion: %zu of %zu neighbouring pairs refused as ambiguous, %zu placed right, %zu placed a whole number of teeth off\n", ambiguous,
              pairs.size(), right, symmetric);
  EXPECT_GE(ambiguous, 1u);
}

TEST(Coarse, SkipOnePairsMatchedTheWrongWayAreRefusedByTheClosedLoop) {
  // CGAL's couplingdown on 8 stops: views two stops apart match the wrong way round (90
  // degrees off: a half turn of the part) and pass every check. Once the neighbouring
  // pairs close the loop of the full turn, those are refused on their own instead of
  // sinking the chain. Nothing accepted is wrong.
  const Turntable t = turntable(read_mesh(data_file("meshes/couplingdown.off")), 8, 0.0005, 3);
  const std::size_t n = t.views.size();
  const CoarsePriors c = coarse_priors(t.views);
  std::size_t refused_by_loop = 0;
  for (const auto& p : c.pairs) {
    const double off = rotation_between_deg(t.truth[p.target].inverse() * t.truth[p.source], p.target_from_source);
    if (p.accepted) {
      EXPECT_LT(off, 1.0) << "pair " << p.source << "-" << p.target;
    }
    if (p.why.find("closed loop") != std::string::npos) {
      ++refused_by_loop;
      EXPECT_NE((p.source + 1) % n, p.target) << "neighbours close the loop; they are not refused by it";
      EXPECT_GT(off, 45) << "refused, and rightly: it was matched the wrong way";
    }
  }
  double worst = 0;
  for (std::size_t v = 1; v < n; ++v) worst = std::max(worst, rotation_between_deg(relative_truth(t, v), c.world_from_view[v]));
  std::printf("couplingdown, 8 views: %zu skip-one pairs refused by the closed loop; chain worst %.3f deg\n", refused_by_loop, worst);
  EXPECT_GE(refused_by_loop, 1u);
  EXPECT_LT(worst, 1.0);
}

TEST(Coarse, AmbiguousPairsAreSettledByIcpWhereOneMotionPasses) {
  // The couplingdown rendered by the simulator on the default rig's tilted table, 8 stops:
  // the features of most neighbouring pairs match two ways about 45 degrees apart. Each
  // motion refined by ICP and checked: where the rival falls into the other's basin or
  // fails, the pair is placed; where both pass, it stays refused, naming both.
  Scratch s;
  const Manifest m = rendered_turntable(s.path("rec"), "meshes/couplingdown.off");
  std::vector<PointCloud> views;
  for (std::size_t v = 0; v < m.views.size(); ++v) {
    PointCloud c = reconstruct_view(s.path("rec"), v);
    NormalOptions no;
    no.viewpoint = Eigen::Vector3d::Zero();
    estimate_normals(c, no);
    views.push_back(std::move(c));
  }
  struct Count {
    std::size_t right = 0, wrong = 0, settled = 0, both = 0;
  };
  const auto count = [&](const std::vector<CoarsePairReport>& pairs) {
    Count c;
    for (const auto& p : pairs) {
      c.both += p.passed_motions.size() > 1;
      if (!p.accepted) continue;
      const Eigen::Isometry3d truth = Eigen::Isometry3d(m.views[p.target].pose) * Eigen::Isometry3d(m.views[p.source].pose).inverse();
      const bool right = rotation_between_deg(truth, p.target_from_source) < 1.0;
      (right ? c.right : c.wrong) += 1;
      if (p.motions_tried > 1) {
        ++c.settled;
        EXPECT_TRUE(right) << "pair " << p.source << "-" << p.target << " settled by ICP on a wrong motion";
      }
    }
    return c;
  };
  CoarseOptions o;
  o.resolve_rivals = false;
  const Count refusing = count(match_neighbours(views, o, 1));
  o.resolve_rivals = true;
  const std::vector<CoarsePairReport> pairs = match_neighbours(views, o, 1);
  const Count settling = count(pairs);
  // A wrong match that passes every check unflagged is possible on such a part (one here,
  // either way); the chain's loop over the full turn is what refuses it (chain_pairs).
  std::printf("couplingdown rendered, 8 neighbouring pairs: refusing ambiguous ones %zu placed right, %zu wrong; settling them %zu right, "
              "%zu wrong (%zu settled, %zu left with two motions passing)\n",
              refusing.right, refusing.wrong, settling.right, settling.wrong, settling.settled, settling.both);
  EXPECT_GE(settling.right, refusing.right + 3);
  EXPECT_LE(settling.wrong, refusing.wrong);
  for (const auto& p : pairs) {
    if (p.passed_motions.size() > 1) {
      EXPECT_NE(p.why.find("pass after ICP"), std::string::npos) << p.why;
    }
  }
}

TEST(Coarse, FreeSpaceTellsARightMotionFromAFlippedOne) {
  const Turntable t = turntable(read_mesh(data_file("meshes/fandisk.off")), 8, 0.0005, 3);
  const Eigen::Isometry3d truth = t.truth[1].inverse() * t.truth[0];
  const double voxel = 0.02 * t.diagonal;
  const double right = free_space(t.views[0], t.views[1], truth, voxel);
  // The same view turned half a turn about view 1's line of sight through the part: it
  // lands on the part, but its far side faces the camera.
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (const auto& p : t.views[1].positions) centre += p / static_cast<double>(t.views[1].size());
  Eigen::Isometry3d flip = Eigen::Isometry3d::Identity();
  flip.linear() = Eigen::AngleAxisd(std::numbers::pi, Eigen::Vector3d::UnitY()).toRotationMatrix();
  flip = Eigen::Translation3d(centre) * flip * Eigen::Translation3d(-centre);
  const double wrong = free_space(t.views[0], t.views[1], flip * truth, voxel);
  std::printf("free space: right motion %.3f, flipped %.3f\n", right, wrong);
  EXPECT_LT(right, 0.02);
  EXPECT_GT(wrong, 0.2);
}

TEST(Coarse, AGapInTheLoopIsClosedByTheOneChoiceThatClosesIt) {
  // Four views a quarter turn apart. Links (0,1) and (3,0) are accepted; (1,2) and (2,3)
  // were left ambiguous, each with a right motion and one 20-30 degrees off among the
  // motions that passed. Only the right pair of choices closes the loop.
  const auto turn = [](double deg) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Eigen::AngleAxisd(deg * std::numbers::pi / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
    return T;
  };
  const auto ring = [&](double a, double b, double c, double d) {
    std::vector<CoarsePairReport> pairs(4);
    for (std::size_t k = 0; k < 4; ++k) {
      pairs[k].source = k;
      pairs[k].target = (k + 1) % 4;
      pairs[k].accepted = true;
      pairs[k].icp_overlap = 0.5;
      pairs[k].target_from_source = turn(-90);
    }
    for (std::size_t k : {1, 2}) {
      pairs[k].accepted = false;
      pairs[k].why = "ambiguous";
    }
    pairs[1].passed_motions = {{turn(a), 0.6, 0.1, 0}, {turn(b), 0.5, 0.1, 0}};
    pairs[2].passed_motions = {{turn(c), 0.6, 0.1, 0}, {turn(d), 0.5, 0.1, 0}};
    return pairs;
  };
  std::vector<CoarsePairReport> pairs = ring(-60, -90, -70, -90);
  const std::vector<Eigen::Isometry3d> world = chain_pairs(pairs, 4);
  EXPECT_TRUE(pairs[1].accepted && pairs[2].accepted);
  EXPECT_LT(rotation_between_deg(pairs[1].target_from_source, turn(-90)), 1e-9) << "the right motion of (1,2)";
  EXPECT_LT(rotation_between_deg(pairs[2].target_from_source, turn(-90)), 1e-9) << "the right motion of (2,3)";
  EXPECT_LT(rotation_between_deg(world[2], turn(180)), 1e-9);
  // Two choices close it (-60 then -120, or -120 then -60): the gap stays refused.
  std::vector<CoarsePairReport> twice = ring(-60, -120, -60, -120);
  expect_error([&] { chain_pairs(twice, 4); }, {"view 2", "cannot be placed"});
}

TEST(Coarse, AChainWhoseCycleDoesNotCloseIsRefused) {
  // Three views a quarter turn apart; pairs (0,1) and (1,2) agree, (2,0) is 20 degrees off.
  const auto turn = [](double deg) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Eigen::AngleAxisd(deg * std::numbers::pi / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
    return T;
  };
  std::vector<CoarsePairReport> pairs(3);
  const std::size_t ends[3][2] = {{0, 1}, {1, 2}, {2, 0}};
  for (std::size_t k = 0; k < 3; ++k) {
    pairs[k].source = ends[k][0];
    pairs[k].target = ends[k][1];
    pairs[k].accepted = true;
    pairs[k].icp_overlap = 0.5;
    pairs[k].target_from_source = turn(-90);  // target_from_source of views 90 degrees apart
  }
  pairs[2].target_from_source = turn(180);  // closes the loop: 90 + 90 + 180
  EXPECT_NO_THROW(chain_pairs(pairs, 3));
  pairs[2].target_from_source = turn(200);
  expect_error([&] { chain_pairs(pairs, 3); }, {"pair (2, 0)", "disagrees by 20.0 deg"});
}
