#pragma once
// The registration benches' sets: a turntable run rendered by the simulator and decoded,
// then per seed the point noise, the views' normals and the priors off by 2-5 degrees and
// 1-2% of the diagonal; and how far a registration's poses lie from the truth.
#include <Eigen/Geometry>
#include <fmt/format.h>
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "core/normals.hpp"
#include "core/point_cloud.hpp"
#include "core/recording.hpp"
#include "reconstruct/reconstruct.hpp"
#include "registration/multiview.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"

namespace scanpipe::bench {

// Each view's rotation error, and its translation error at its centroid as a share of
// the diagonal: with view 0 held at its true pose (as the registration holds it), and
// "aligned", after the one rigid motion of the whole set that best fits it to the truth.
struct Errors {
  double mean_deg = 0, worst_deg = 0, mean_translation = 0, worst_translation = 0;
  double aligned_mean_deg = 0, aligned_mean_translation = 0;
};

// The rigid motion taking the estimated set onto the true one, least squares over up to
// 200 points of each view (Umeyama): the frame a set is scored in when no view is special.
inline Eigen::Isometry3d common_motion(const std::vector<Eigen::Isometry3d>& truth, const std::vector<Eigen::Isometry3d>& est,
                                       const std::vector<PointCloud>& views) {
  std::vector<Eigen::Vector3d> from, to;
  for (std::size_t v = 0; v < views.size(); ++v)
    for (std::size_t i = 0; i < views[v].size(); i += std::max<std::size_t>(1, views[v].size() / 200)) {
      from.push_back(est[v] * views[v].positions[i]);
      to.push_back(truth[v] * views[v].positions[i]);
    }
  const auto n = static_cast<Eigen::Index>(from.size());
  const Eigen::Matrix3Xd A = Eigen::Map<const Eigen::Matrix3Xd>(from.data()->data(), 3, n);
  const Eigen::Matrix3Xd B = Eigen::Map<const Eigen::Matrix3Xd>(to.data()->data(), 3, n);
  return Eigen::Isometry3d(Eigen::umeyama(A, B, false));
}

inline Errors errors(const std::vector<Eigen::Isometry3d>& truth, const std::vector<Eigen::Isometry3d>& est, const std::vector<PointCloud>& views,
                     double diag) {
  Errors e;
  const Eigen::Isometry3d G = common_motion(truth, est, views);
  const double n = static_cast<double>(truth.size());
  for (std::size_t v = 0; v < truth.size(); ++v) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (const auto& p : views[v].positions) c += p / static_cast<double>(views[v].size());
    e.aligned_mean_deg += rotation_between_deg(truth[v], G * est[v]) / n;
    e.aligned_mean_translation += (G * est[v] * c - truth[v] * c).norm() / diag / n;
    if (v == 0) continue;
    const double deg = rotation_between_deg(truth[v], est[v]);
    e.mean_deg += deg / (n - 1);
    e.worst_deg = std::max(e.worst_deg, deg);
    const double t = (est[v] * c - truth[v] * c).norm() / diag;
    e.mean_translation += t / (n - 1);
    e.worst_translation = std::max(e.worst_translation, t);
  }
  return e;
}

// The views as the bench registers them: positions and normals, the normals estimated on
// the pixel grid (oriented to the camera) from the positions given; `grid_radius` -1: the
// window chosen from the view's noise (`--normal-window auto`), 0: the grid triangles.
inline std::vector<PointCloud> with_normals(std::vector<PointCloud> organized, int grid_radius) {
  std::vector<PointCloud> views;
  for (PointCloud& c : organized) {
    NormalOptions no;
    no.viewpoint = Eigen::Vector3d::Zero();
    no.grid_radius = grid_radius;
    estimate_normals(c, no);
    PointCloud kept;  // the pixel grid kept: the registration projects organized views onto their window planes
    kept.positions = std::move(c.positions);
    kept.normals = std::move(c.normals);
    kept.pixels = std::move(c.pixels);
    kept.width = c.width;
    kept.height = c.height;
    views.push_back(std::move(kept));
  }
  return views;
}

// The point noise added to the decoded views.
struct Noise {
  double share = 0.0005;  // standard deviation per axis (along_rays: along the ray), a share of the diagonal
  // Along each point's camera ray only, as a structured-light decode errs: the camera's
  // pixel is fixed and the depth triangulated along its ray. Otherwise on every axis (the
  // bench's default, which also moves points across the surface, past creases and edges).
  bool along_rays = false;
  // The normals estimated on the decoded view before the noise (the bench's protocol
  // before session 24: ours then had normals the added noise never reached, where Open3D's
  // script estimates its own from the noisy points), not after it.
  bool normals_before = false;
};

// Point noise and priors of one seed (seed 0: the bench's single set of earlier runs).
// `clean` holds the decoded views on their pixel grids, in their camera frames. Returns the
// seconds the views' normals took: a scan spends them before its registration, Open3D's
// script inside its time.
inline double noisy_set(const std::vector<PointCloud>& clean, const std::vector<Eigen::Isometry3d>& truth, const Noise& noise, double diag, int seed,
                        int grid_radius, std::vector<PointCloud>& views, std::vector<Eigen::Isometry3d>& priors) {
  std::mt19937 rng(static_cast<unsigned>(17 + 101 * seed));
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> g(0, noise.share * diag);
  std::vector<PointCloud> noisy = clean;
  for (auto& view : noisy)
    for (auto& p : view.positions) p += noise.along_rays ? Eigen::Vector3d(g(rng) * p.normalized()) : Eigen::Vector3d(g(rng), g(rng), g(rng));
  const auto t0 = std::chrono::steady_clock::now();
  if (noise.normals_before) {
    views = with_normals(clean, grid_radius);
    for (std::size_t v = 0; v < views.size(); ++v) views[v].positions = std::move(noisy[v].positions);
  } else {
    views = with_normals(std::move(noisy), grid_radius);
  }
  const double normals_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  priors.clear();
  for (std::size_t v = 0; v < views.size(); ++v) {
    Eigen::Isometry3d off = Eigen::Isometry3d::Identity();
    if (v) {
      off.linear() = Eigen::AngleAxisd((3.5 + 1.5 * u(rng)) * std::numbers::pi / 180, Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized()).toRotationMatrix();
      off.translation() = (0.015 + 0.005 * u(rng)) * diag * Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
    }
    priors.push_back(off * truth[v]);  // about the part, the scene's origin
  }
  return normals_seconds;
}

// A registration's world_from_view poses, to score with errors().
inline std::vector<Eigen::Isometry3d> estimated_poses(const MultiviewResult& r) {
  std::vector<Eigen::Isometry3d> est;
  for (const auto& p : r.poses) est.push_back(p.world_from_view);
  return est;
}

// A turntable run rendered into `dir` and decoded: each view on its pixel grid in its camera
// frame, its true world_from_view, and the largest view's diagonal (the scale errors are in).
struct TurntableSet {
  std::vector<PointCloud> clean;
  std::vector<Eigen::Isometry3d> truth;
  double diag = 0;
};

inline TurntableSet rendered_turntable(const sim::Rig& rig, const std::string& dir) {
  std::filesystem::remove_all(dir);
  const sim::Renderer ren(rig, sim::load_scene(rig));
  const Manifest m = sim::render_recording(ren, dir + "/rec");
  TurntableSet s;
  for (std::size_t v = 0; v < m.views.size(); ++v) {
    s.clean.push_back(reconstruct_view(dir + "/rec", v));
    // A mesh in other units than CGAL's usual (the armadillo is about 150 units tall) is out of
    // the camera's view at the default scale: said so, not an empty cloud's error later.
    if (s.clean.back().empty())
      throw Error(rig.scene.mesh, "scale", fmt::format("view {} decoded no point at scale {:g} (mesh units to mm): the part is not in "
                                                                  "the camera's view (a mesh in other units needs another scale)", v, rig.scene.scale));
    s.truth.emplace_back(Eigen::Isometry3d(m.views[v].pose).inverse());
    s.diag = std::max(s.diag, bounding_box(s.clean.back().positions).diagonal());
  }
  return s;
}

// `renders` renders of the same run, the camera's sensor noise drawn with the seeds 1 to
// `renders` (the rig's own draw is seed 1): the decoded views' own error is fixed by it,
// the same for every seed of added noise and priors, and a set's registration error moves
// with it more than with those (docs/registration.md, "One render is one draw").
inline std::vector<TurntableSet> rendered_turntables(sim::Rig rig, const std::string& dir, int renders) {
  std::vector<TurntableSet> sets;
  for (int r = 0; r < renders; ++r) {
    rig.noise.seed = static_cast<std::uint64_t>(1 + r);
    sets.push_back(rendered_turntable(rig, dir + "-render" + std::to_string(1 + r)));
  }
  return sets;
}

}  // namespace scanpipe::bench
