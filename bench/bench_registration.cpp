// Multi-view registration against Open3D's tuned multiway registration, on the same views
// in the same run: turntable sets rendered by the simulator (CGAL meshes scaled to a
// 145-160 mm diagonal), decoded, with point noise of a share of the diagonal added, and a
// prior off by 2-5 degrees and 1-2% of the diagonal per view (about the part). Prints each
// method's mean and worst rotation error per view, mean and worst translation error (as a
// share of the diagonal, at the view's points' centroid), seconds, the time ratio, and the
// mean errors again after the one rigid motion of the set that best fits it to the truth
// (view 0 is then scored too; its own error no longer counts against the others). Then the same views with
// no prior: neighbouring pairs placed by features (ours: FPFH, mutual matches, RANSAC,
// ICP; Open3D's FPFH and RANSAC with its mutual filter, then ICP), each pair counted as
// placed (within 1 degree of the truth), refused (a failure reported as one), or
// misplaced (accepted but wrong: the failure that must not happen).
// SCANPIPE_NO_PRIOR_ONLY=1 runs that part alone; SCANPIPE_DEBUG=1 prints every pair.
//
// Each set is registered from several seeds of noise and priors (--seeds=N, default 4):
// one seed's error moves by a third from seed to seed, more than most changes measured.
//
// Each view's normals are estimated after the noise is added, on its pixel grid, by the
// window fit whose size follows the view's noise (`--normal-window auto`); the row "grid
// triangles" registers the same noise and priors with the triangles' normals (a scan's
// default); the seconds those normals take are printed on a line of their own (a scan
// spends them before its registration, Open3D's script inside its own time).
// --normals-before-noise estimates them on the decoded view before the noise (the
// protocol of the runs before session 24; Open3D's script estimates its own either way).
// --ray-noise adds the noise along each point's camera ray instead of on every axis: a
// structured-light decode's own error (docs/registration.md, "Noise along the rays").
// Each set also prints how the reported 1-sigma holds: the views' errors over it, with the
// default uncertainty and with the residuals counted as independent (docs/registration.md,
// "How far the uncertainty holds").
//
// --renders=K spreads the seeds over K renders of each set, each with its own draw of the
// camera's sensor noise (seed s on render s mod K; 1, the default, is the rig's own draw):
// the decoded views' own error is fixed by that draw, and a set's error moves with it
// (docs/registration.md, "One render is one draw").
//
// --scale=S: the meshes' units to mm (100 by default, for CGAL's meshes of about 1.5 units;
// the armadillo, 151 units tall, takes 1).
//
//   bench_registration [--seeds=N] [--renders=K] [--scale=S] [--normals-before-noise] [--ray-noise] [views = 8] [noise = 0.0005] [meshes ...]
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "bench_rig.hpp"
#include "registration_sets.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/memory.hpp"
#include "core/normals.hpp"
#include "core/recording.hpp"
#include "reconstruct/reconstruct.hpp"
#include "registration/coarse.hpp"
#include "registration/multiview.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"

using namespace scanpipe;
using bench::Errors;
using bench::Noise;
using bench::errors;
using bench::estimated_poses;
using bench::noisy_set;
namespace fs = std::filesystem;

namespace {

// A 4 x 4 matrix written row by row (the Open3D script's JSON).
Eigen::Isometry3d row_major(const nlohmann::json& rows) {
  Eigen::Matrix4d M;
  for (int i = 0; i < 16; ++i) M(i / 4, i % 4) = rows[static_cast<std::size_t>(i)].get<double>();
  return Eigen::Isometry3d(M);
}

struct PairCounts {
  std::size_t placed = 0, refused = 0, misplaced = 0;
};

void count(PairCounts& c, bool accepted, const Eigen::Isometry3d& truth, const Eigen::Isometry3d& found) {
  if (!accepted) ++c.refused;
  else if (rotation_between_deg(truth, found) < 1) ++c.placed;
  else ++c.misplaced;
}

// Neighbouring pairs (v, v+1), the loop closed, with no prior; then our whole set from
// the chained priors.
void no_prior(const std::vector<PointCloud>& views, const std::vector<Eigen::Isometry3d>& truth, double diag, const std::string& dir) {
  const std::size_t n = views.size();
  const auto t0 = std::chrono::steady_clock::now();
  CoarsePriors c;
  CoarseOptions co;
  c.pairs = match_neighbours(views, co, 2);
  if (std::getenv("SCANPIPE_DEBUG"))
    for (const auto& p : c.pairs)
      std::printf("  %zu-%zu %zu matches %zu inliers ov %.2f free %.3f: %s; features off %.2f deg, after ICP %.2f deg\n", p.source, p.target,
                  p.coarse.matches, p.coarse.inliers, p.coarse.overlap, p.free_space, p.why.c_str(),
                  rotation_between_deg(truth[p.target].inverse() * truth[p.source], p.coarse.target_from_source),
                  rotation_between_deg(truth[p.target].inverse() * truth[p.source], p.target_from_source));
  // Chained before counting: the loop of the full turn can settle a neighbouring pair.
  std::string chain_error;
  try {
    c.world_from_view = chain_pairs(c.pairs, n);
  } catch (const Error& e) {
    chain_error = e.what();
  }
  c.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  PairCounts ours, theirs;
  for (const auto& p : c.pairs)
    if ((p.source + 1) % n == p.target) count(ours, p.accepted, truth[p.target].inverse() * truth[p.source], p.target_from_source);
  const std::string cmd = "/usr/bin/python3 " + std::string(SCANPIPE_BENCH_DIR) + "/open3d_registration.py " + dir + " " + std::to_string(diag) + " --no-prior";
  if (std::system(cmd.c_str()) != 0) {
    std::fprintf(stderr, "the Open3D script failed (no prior)\n");
    return;
  }
  const auto o3d = nlohmann::json::parse(std::ifstream(dir + "/open3d_pairs.json"));
  for (std::size_t v = 0; v < n; ++v) {
    const auto& p = o3d["pairs"][v];
    count(theirs, p["accepted"].get<bool>(), truth[(v + 1) % n].inverse() * truth[v], row_major(p["target_from_source"]));
  }
  const double o3d_s = o3d["seconds"].get<double>();
  std::printf("%-22s no prior, %zu neighbouring pairs: scanpipe placed %zu, refused %zu, misplaced %zu (%.2f s, %.2fx); "
              "open3d placed %zu, refused %zu, misplaced %zu (%.2f s)\n",
              "", n, ours.placed, ours.refused, ours.misplaced, c.seconds, c.seconds / o3d_s, theirs.placed, theirs.refused, theirs.misplaced, o3d_s);
  if (!chain_error.empty()) {
    std::printf("%-22s no prior, then registered: failed: %s\n", "", chain_error.c_str());
    return;
  }
  try {
    const MultiviewResult r = register_views(views, c.world_from_view);
    std::vector<Eigen::Isometry3d> est, rel;
    for (std::size_t v = 0; v < n; ++v) {
      est.push_back(r.poses[v].world_from_view);
      rel.push_back(truth[0].inverse() * truth[v]);
    }
    const Errors e = errors(rel, est, views, diag);
    std::printf("%-22s no prior, then registered: mean %.4f deg, worst %.4f deg, mean t %.4f%%, worst t %.4f%%, %.2f s in all\n", "", e.mean_deg,
                e.worst_deg, 100 * e.mean_translation, 100 * e.worst_translation, c.seconds + r.seconds);
  } catch (const Error& e) {
    std::printf("%-22s no prior, then registered: failed: %s\n", "", e.what());
  }
}

// Mean over the seeds of each seed's mean rotation error, the worst seed's mean, the worst
// view of any seed, and the mean seconds.
struct Summary {
  double mean_deg = 0, worst_seed_deg = 0, worst_deg = 0, mean_translation = 0, worst_translation = 0, seconds = 0;
  double aligned_deg = 0, aligned_translation = 0;
  void add(const Errors& e, double seconds, int seeds) {
    aligned_deg += e.aligned_mean_deg / seeds;
    aligned_translation += e.aligned_mean_translation / seeds;
    mean_deg += e.mean_deg / seeds;
    worst_seed_deg = std::max(worst_seed_deg, e.mean_deg);
    worst_deg = std::max(worst_deg, e.worst_deg);
    mean_translation += e.mean_translation / seeds;
    worst_translation = std::max(worst_translation, e.worst_translation);
    this->seconds += seconds / seeds;
  }
};

void print(const char* mesh, const char* method, const Summary& s, double o3d_seconds) {
  std::printf("%-22s %-18s %10.4f %10.4f %10.4f %10.4f %12.4f %8.2f %7.2fx %11.4f %11.4f\n", mesh, method, s.mean_deg, s.worst_seed_deg,
              s.worst_deg, 100 * s.mean_translation, 100 * s.worst_translation, s.seconds, s.seconds / o3d_seconds, s.aligned_deg,
              100 * s.aligned_translation);
}

// How the reported 1-sigma holds: each free view's error over it, the rotation and the
// view's motion at the part's centre (where translation_sigma is given), mean over the
// views. A calibrated normal error gives 0.8 (one axis) to 1.6 (three alike).
struct SigmaRatio {
  double rotation = 0, translation = 0;
  void add(const std::vector<Eigen::Isometry3d>& truth, const MultiviewResult& r, const Eigen::Vector3d& centre, int seeds) {
    const double n = static_cast<double>(truth.size() - 1) * seeds;
    for (std::size_t v = 1; v < truth.size(); ++v) {
      const Eigen::Isometry3d& est = r.poses[v].world_from_view;
      rotation += rotation_between_deg(truth[v], est) / r.poses[v].rotation_sigma_deg / n;
      translation += ((est * truth[v].inverse()) * centre - centre).norm() / r.poses[v].translation_sigma / n;
    }
  }
};

// Open3D's multiway registration of the views in `dir` from `priors`.
std::vector<Eigen::Isometry3d> open3d_poses(const std::vector<PointCloud>& views, const std::vector<Eigen::Isometry3d>& priors, double diag,
                                            const std::string& dir, double& seconds) {
  nlohmann::json jp = nlohmann::json::array();
  for (std::size_t v = 0; v < views.size(); ++v) {
    write_cloud(dir + "/view_" + std::to_string(v) + ".ply", views[v]);
    std::vector<double> rows;
    for (int i = 0; i < 16; ++i) rows.push_back(priors[v].matrix()(i / 4, i % 4));
    jp.push_back(rows);
  }
  std::ofstream(dir + "/priors.json") << jp.dump();
  const std::string cmd = "/usr/bin/python3 " + std::string(SCANPIPE_BENCH_DIR) + "/open3d_registration.py " + dir + " " + std::to_string(diag);
  if (std::system(cmd.c_str()) != 0) throw std::runtime_error("the Open3D script failed");
  const auto o3d = nlohmann::json::parse(std::ifstream(dir + "/open3d.json"));
  std::vector<Eigen::Isometry3d> theirs;
  for (const auto& p : o3d["poses"]) theirs.push_back(row_major(p));
  seconds = o3d["seconds"].get<double>();
  return theirs;
}

}  // namespace

int main(int argc, char** argv) try {
  scanpipe::keep_freed_memory();  // as the scanpipe command does
  // SCANPIPE_NO_PRIOR_ONLY: only the no-prior part (no Open3D multiway run).
  const bool only_no_prior = std::getenv("SCANPIPE_NO_PRIOR_ONLY") != nullptr;
  int seeds = 4, renders = 1;
  double scale = bench::cgal_mesh_scale;
  Noise noise;
  std::vector<std::string> args;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a.rfind("--seeds=", 0) == 0 || a.rfind("--renders=", 0) == 0) {
      const std::size_t eq = a.find('=');
      char* end = nullptr;
      const long c = std::strtol(a.c_str() + eq + 1, &end, 10);
      if (end == a.c_str() + eq + 1 || *end != '\0' || c < 1 || c > 1000) {
        std::fprintf(stderr, "bench_registration: %s: '%s' is not a count from 1 to 1000\n", a.substr(0, eq).c_str(), a.c_str() + eq + 1);
        return 2;
      }
      (a.rfind("--seeds=", 0) == 0 ? seeds : renders) = static_cast<int>(c);
    } else if (a.rfind("--scale=", 0) == 0) {
      char* end = nullptr;
      scale = std::strtod(a.c_str() + 8, &end);
      if (end == a.c_str() + 8 || *end != '\0' || !(scale > 0) || !std::isfinite(scale)) {
        std::fprintf(stderr, "bench_registration: --scale: '%s' is not a positive number\n", a.c_str() + 8);
        return 2;
      }
    } else if (a == "--normals-before-noise") {
      noise.normals_before = true;
    } else if (a == "--ray-noise") {
      noise.along_rays = true;
    } else {
      args.push_back(a);
    }
  }
  const int n = args.size() > 0 ? std::atoi(args[0].c_str()) : 8;
  if (args.size() > 1) noise.share = std::atof(args[1].c_str());
  std::vector<std::string> meshes(args.begin() + std::min<std::ptrdiff_t>(2, static_cast<std::ptrdiff_t>(args.size())), args.end());
  if (meshes.empty()) meshes = {"meshes/fandisk.off", "meshes/bunny00.off", "meshes/couplingdown.off"};
  if (renders > seeds) {
    std::fprintf(stderr, "bench_registration: --renders=%d: more renders than seeds (%d) leaves some unused\n", renders, seeds);
    return 2;
  }
  std::printf("%d views, point noise %.3g%% of the diagonal %s, normals estimated %s it, priors 2-5 deg and 1-2%% off, %d seeds of noise and "
              "priors over %d render(s) of the sensor noise; Open3D 0.16 multiway (tuned) in the same run\n", n, 100 * noise.share,
              noise.along_rays ? "along the camera rays" : "per axis", noise.normals_before ? "before" : "after", seeds, renders);
  std::printf("%-22s %-18s %10s %10s %10s %10s %12s %8s %8s %11s %11s\n", "mesh", "method", "mean deg", "worst seed", "worst view", "mean t %",
              "worst t %", "seconds", "time/o3d", "aligned deg", "aligned t %");
  for (const std::string& mesh : meshes) {
    const std::string dir = "/tmp/scanpipe-bench-registration";
    const std::vector<bench::TurntableSet> sets = bench::rendered_turntables(bench::turntable_rig(mesh, n, true, scale), dir, renders);
    const bench::TurntableSet& first = sets[0];  // the no-prior part's render
    const std::vector<Eigen::Isometry3d>& truth = first.truth;  // the same poses in every render
    std::vector<PointCloud> views;
    std::vector<Eigen::Isometry3d> priors;
    if (only_no_prior) {
      noisy_set(first.clean, truth, noise, first.diag, 0, -1, views, priors);
      for (std::size_t v = 0; v < views.size(); ++v) write_cloud(dir + "/view_" + std::to_string(v) + ".ply", views[v]);
      nlohmann::json jt = nlohmann::json::array();
      for (const auto& T : truth) jt.push_back(std::vector<double>(T.matrix().data(), T.matrix().data() + 16));
      std::ofstream(dir + "/priors.json") << jt.dump();  // only their count is read
      std::printf("%s\n", mesh.c_str());
      no_prior(views, truth, first.diag, dir);
      continue;
    }
    // Ours with the defaults, then five variants: the final pass with the refreshes' own
    // symmetric residual (final_symmetry 1), no final pass over more samples, pairs held to
    // normals that agree within 20 degrees (--pair-normal-agreement), the points as decoded
    // instead of projected onto their window planes (window_plane_turn_deg 0), and the final
    // pass keeping its pairs to crease points (final_crease_turn_deg 0); Open3D.
    MultiviewOptions symmetric_final, no_final, agreeing, unprojected, crease_kept;
    symmetric_final.final_symmetry = 1;
    no_final.final_samples = 0;
    agreeing.pair_normal_agreement_deg = 20;
    unprojected.window_plane_turn_deg = 0;
    crease_kept.final_crease_turn_deg = 0;
    const std::vector<std::pair<const char*, MultiviewOptions>> variants{{"symmetric final", symmetric_final},
                                                                         {"no final pass", no_final},
                                                                         {"agreeing pairs", agreeing},
                                                                         {"points unprojected", unprojected},
                                                                         {"crease pairs kept", crease_kept}};
    Summary ours, theirs, triangles;
    std::vector<Summary> ours_variant(variants.size());
    SigmaRatio sigma_sandwich, sigma_independent;
    std::size_t accepted = 0, candidates = 0;
    int converged = 0, refreshes = 0;
    double pairwise = 0, joint = 0, normals_window = 0, normals_triangles = 0;
    for (int seed = 0; seed < seeds; ++seed) {
      const bench::TurntableSet& set = sets[static_cast<std::size_t>(seed % renders)];
      const double diag = set.diag;
      normals_window += noisy_set(set.clean, truth, noise, diag, seed, -1, views, priors) / seeds;
      const MultiviewResult a = register_views(views, priors);
      {  // the same poses, their uncertainty from the residuals as independent
        MultiviewOptions independent;
        independent.uncertainty_cell = 0;
        const Eigen::Vector3d centre = registration_frame(views, priors).centre;
        sigma_sandwich.add(truth, a, centre, seeds);
        sigma_independent.add(truth, register_views(views, priors, independent), centre, seeds);
      }
      for (std::size_t k = 0; k < variants.size(); ++k) {
        const MultiviewResult b = register_views(views, priors, variants[k].second);
        ours_variant[k].add(errors(truth, estimated_poses(b), views, diag), b.seconds, seeds);
      }
      {  // the same noise and priors, the views' normals from the grid triangles
        std::vector<PointCloud> tri_views;
        std::vector<Eigen::Isometry3d> tri_priors;
        normals_triangles += noisy_set(set.clean, truth, noise, diag, seed, 0, tri_views, tri_priors) / seeds;
        const MultiviewResult t = register_views(tri_views, tri_priors);
        triangles.add(errors(truth, estimated_poses(t), tri_views, diag), t.seconds, seeds);
      }
      double o3d_s = 0;
      const std::vector<Eigen::Isometry3d> c = open3d_poses(views, priors, diag, dir, o3d_s);
      ours.add(errors(truth, estimated_poses(a), views, diag), a.seconds, seeds);
      theirs.add(errors(truth, c, views, diag), o3d_s, seeds);
      for (const auto& p : a.pairs) accepted += p.accepted;
      candidates += a.pairs.size();
      converged += a.joint_converged;
      refreshes += a.joint_refreshes;
      pairwise += a.pairwise_seconds / seeds;
      joint += a.joint_seconds / seeds;
    }
    print(mesh.c_str(), "scanpipe", ours, theirs.seconds);
    for (std::size_t k = 0; k < variants.size(); ++k) print("", variants[k].first, ours_variant[k], theirs.seconds);
    print("", "grid triangles", triangles, theirs.seconds);
    print("", "open3d", theirs, theirs.seconds);
    std::printf("%-22s scanpipe accepted %zu of %zu candidate pairs over the seeds; %.2f s pairwise, %.2f s joint (mean); the joint "
                "refinement converged on %d of %d seeds, %.1f refreshes (mean, the final pass's included)\n",
                "", accepted, candidates, pairwise, joint, converged, seeds, static_cast<double>(refreshes) / seeds);
    std::printf("%-22s the views' normals, not in the seconds above: the window %.2f s, the triangles %.2f s a set (mean); with them "
                "scanpipe takes %.2fx and %.2fx Open3D's time\n",
                "", normals_window, normals_triangles, (ours.seconds + normals_window) / theirs.seconds,
                (triangles.seconds + normals_triangles) / theirs.seconds);
    std::printf("%-22s scanpipe's 1-sigma: error over it %.2f in rotation, %.2f in translation (residuals as independent, "
                "uncertainty_cell 0: %.2f, %.2f); calibrated 0.8-1.6\n",
                "", sigma_sandwich.rotation, sigma_sandwich.translation, sigma_independent.rotation, sigma_independent.translation);
    noisy_set(first.clean, truth, noise, first.diag, 0, -1, views, priors);
    no_prior(views, truth, first.diag, dir);
    std::fflush(stdout);
  }
  return 0;
} catch (const scanpipe::Error& e) {
  std::fprintf(stderr, "bench_registration: %s\n", e.what());
  return 1;
}
