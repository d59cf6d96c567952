// Point-to-plane ICP recovers known rigid motions of a real mesh's samples.
#include <gtest/gtest.h>

#include <numbers>

#include "core/io.hpp"
#include "core/sampling.hpp"
#include "registration/registration.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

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
  EXPECT_GT(r.pairs, 10000u);
}

TEST(Registration, BadInput) {
  PointCloud a, b;
  expect_error([&] { icp_point_to_plane(a, b); }, {"both clouds"});
  a.positions = {{0, 0, 0}};
  b.positions = {{0, 0, 0}};
  expect_error([&] { icp_point_to_plane(a, b); }, {"needs normals"});
}
