// The replay job end to end against its floor, in the same run: an 8-view turntable
// recording of the default rig (1280 x 1024, the default pattern set) rendered by the
// simulator, its frames as PGM files (what `scan --record` writes) and then the same
// frames as PNG (what `sim render` writes by default), each
//   baseline: only reading the recording's image files and decoding them, the views shared
//             out over the same 2 threads;
//   replay:   scanpipe's replay() (read, decode, triangulate, normals, denoise, register,
//             merge, simplify to 10%), timed from its start to the simplified cloud.
// Prints the ratio, the breakdown by stage, the final cloud's mean distance to the true
// part as a share of its diagonal (with the best single view's), and each view's pose
// error after registration (a view more than 1 degree off counts as misplaced). The PGM
// recording is also replayed with each view's normals from the pixel window (auto), and
// as before session 26: the joint registration's pairs the nearest points whatever their
// normals, and its normals those each view was denoised along (not refitted after).
//
//   bench_scan [scene ...]     (default: builtin:part meshes/fandisk.off meshes/bunny00.off)
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "bench_common.hpp"
#include "bench_rig.hpp"
#include "core/memory.hpp"
#include "core/recording.hpp"
#include "pipeline/scan.hpp"
#include "reconstruct/reconstruct.hpp"
#include "registration/multiview.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"

using namespace scanpipe;
namespace fs = std::filesystem;

namespace {

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Read every frame file of every view and decode it; views over 2 threads.
double read_and_decode(const std::string& dir, const Manifest& m) {
  const auto t0 = std::chrono::steady_clock::now();
  std::size_t valid = 0;
#pragma omp parallel for schedule(dynamic) num_threads(2) reduction(+ : valid)
  for (std::size_t v = 0; v < m.views.size(); ++v) {
    Decoder decoder(m.patterns, m.camera.width, m.camera.height, m.bit_depth);
    for (std::size_t k = 0; k < m.views[v].frames.size(); ++k) decoder.add(read_recorded_frame(dir, m, v, k).data());
    const DecodedView d = decoder.finish();
    for (const float c : d.column) valid += !std::isnan(c);
  }
  std::printf("    (baseline decoded %zu pixels)\n", valid);
  return since(t0);
}

struct PoseErrors {
  double mean = 0, worst = 0;
  double mean_translation = 0;  // mm, at each view's merged points' centroid
  std::size_t misplaced = 0;
};

PoseErrors pose_errors(const ScanResult& r, const Manifest& m) {
  PoseErrors e;
  const std::size_t n = m.views.size();
  std::vector<Eigen::Vector3d> centroid(n, Eigen::Vector3d::Zero());  // in the world, as placed
  std::vector<double> count(n, 0);
  for (std::size_t i = 0; i < r.merge.merged.size(); ++i) {
    const auto v = static_cast<std::size_t>(r.merge.merged.view_ids[i]);
    centroid[v] += r.merge.merged.positions[i];
    ++count[v];
  }
  for (std::size_t v = 1; v < n; ++v) {
    const Eigen::Isometry3d truth = Eigen::Isometry3d(m.views[v].pose).inverse(), placed = r.merge.registration.poses[v].world_from_view;
    const double deg = rotation_between_deg(truth, placed);
    e.worst = std::max(e.worst, deg);
    e.mean += deg / static_cast<double>(n - 1);
    e.misplaced += deg > 1.0;
    const Eigen::Vector3d c = placed.inverse() * (centroid[v] / std::max(count[v], 1.0));  // in the view's frame
    e.mean_translation += (placed * c - truth * c).norm() / static_cast<double>(n - 1);
  }
  return e;
}

// The replay's own work ends at the simplified cloud; scoring it against the true part,
// which only a simulated recording allows, comes after and is not counted.
double replay_seconds(const ScanResult& r) { return r.capture_seconds + r.final_seconds; }

void print_replay(const ScanResult& r, const Manifest& m, double floor_s) {
  double decode = 0, triangulate = 0, normals = 0, denoise = 0;
  for (const auto& v : r.views) {
    decode += v.decode_seconds;
    triangulate += v.triangulate_seconds;
    normals += v.normals_seconds;
    denoise += v.denoise_seconds;
  }
  std::printf("  replay %.2f s to the simplified cloud (%.2f s with the accuracy scoring after it), read+decode %.2f s: %.2fx\n", replay_seconds(r),
              r.seconds, floor_s, replay_seconds(r) / floor_s);
  std::printf("  the last frame read at %.2f s; stages (thread busy time, overlapped): decode %.2f s, triangulate %.2f s, normals %.2f s "
              "(window radius %d on view 0), denoise %.2f s; after the last frame: the last view %.2f s, register %.2f s, merge and simplify "
              "%.2f s (transform %.2f s, low-quality points %.2f s, simplify %.2f s, fusion %.2f s)\n",
              r.capture_seconds, decode, triangulate, normals, r.views.empty() ? 0 : r.views[0].normal_window, denoise, r.last_view_seconds,
              r.register_seconds, r.merge_simplify_seconds, r.merge.seconds.transform, r.merge.seconds.low_quality, r.merge.seconds.simplify,
              r.merge.seconds.fuse);
  const PoseErrors e = pose_errors(r, m);
  std::printf("  poses: mean %.4f deg, worst %.4f deg from the truth, %zu misplaced; mean %.4f mm off at each view's centroid\n", e.mean, e.worst,
              e.misplaced, e.mean_translation);
  if (r.accuracy && r.best_view_accuracy)
    std::printf("  accuracy: %zu points kept, mean distance to the true part %.4f mm = %.4f%% of its diagonal; best single view %.4f mm (%.4f%%)\n",
                r.merge.reduced.size(), r.accuracy->mean, 100 * r.accuracy->mean / r.accuracy->diagonal, r.best_view_accuracy->mean,
                100 * r.best_view_accuracy->mean / r.best_view_accuracy->diagonal);
  if (r.accuracy && r.unfused_accuracy)  // the same kept points as the views measured them: what the fusion gained
    std::printf("  fusion of the kept points: %.4f mm unfused -> %.4f mm fused (%.2fx), %.2f s\n", r.unfused_accuracy->mean, r.accuracy->mean,
                r.accuracy->mean / r.unfused_accuracy->mean, r.merge.seconds.fuse);
}

// The same recording replayed with other options (`what` says which), against the
// default replay `r` and its pose errors `d`.
void print_variant(const std::string& dir, const ScanResult& r, const PoseErrors& d, const Manifest& m, const char* what, const ScanOptions& o) {
  const ScanResult t = replay(dir, o);
  const PoseErrors e = pose_errors(t, m);
  double normals_seconds = 0;
  for (const auto& v : t.views) normals_seconds += v.normals_seconds;
  std::printf("  %s (normal window radius %d on view 0): replay %.2f s (%.2fx the default's), normals %.2f s, register %.2f s (the default's %.2f), "
              "poses mean %.4f deg and %.4f mm (the default's %.4f and %.4f)",
              what, t.views.empty() ? 0 : t.views[0].normal_window, replay_seconds(t), replay_seconds(t) / replay_seconds(r), normals_seconds,
              t.register_seconds, r.register_seconds, e.mean, e.mean_translation, d.mean, d.mean_translation);
  if (t.accuracy && t.best_view_accuracy && r.accuracy && r.best_view_accuracy)
    std::printf(", mean distance %.4f mm (the default's %.4f), best single view %.4f mm (%.4f)", t.accuracy->mean, r.accuracy->mean,
                t.best_view_accuracy->mean, r.best_view_accuracy->mean);
  std::printf("\n");
}

// One recording of the scene in the format: the baseline, the replay, and what it found;
// for PGM also the replay with the window's normals, and as before session 26 (the
// registration's pairs the nearest points, its normals those the views were denoised along).
void bench_recording(const std::string& scene, const sim::Renderer& renderer, FrameFormat format) {
  const std::string dir = "/tmp/scanpipe-bench-scan";
  fs::remove_all(dir);
  const Manifest m = sim::render_recording(renderer, dir, {}, format);
  std::printf("%s, %s frames: %zu views of %d x %d, %zu frames each\n", scene.c_str(), extension(format) + 1, m.views.size(), m.camera.width,
              m.camera.height, m.views[0].frames.size());
  const double floor_s = read_and_decode(dir, m);
  const ScanResult r = replay(dir, ScanOptions{});
  print_replay(r, m, floor_s);
  if (format == FrameFormat::pgm) {
    ScanOptions window, nearest;
    window.normals.grid_radius = -1;
    nearest.merge.registration.pair_normal_agreement_deg = 0;
    nearest.refit_registration_normals = false;
    const PoseErrors d = pose_errors(r, m);
    print_variant(dir, r, d, m, "with the window's normals", window);
    print_variant(dir, r, d, m, "as before session 26 (nearest pairs, the normals the views were denoised along)", nearest);
  }
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  scanpipe::keep_freed_memory();  // as the scanpipe command does
  std::vector<std::string> scenes;
  for (int i = 1; i < argc; ++i) scenes.emplace_back(argv[i]);
  if (scenes.empty()) scenes = {"builtin:part", "meshes/fandisk.off", "meshes/bunny00.off"};
  std::printf("8-view turntable recordings of the default rig, replayed; baseline: reading and decoding the frame files on 2 threads\n");
  for (const std::string& scene : scenes) {
    sim::Rig rig = sim::load_rig(sim::default_rig_path());
    if (scene != "builtin:part") {
      rig.scene.mesh = bench::data_file(scene);
      rig.scene.scale = bench::cgal_mesh_scale;
    }
    sim::set_turntable_run(rig, 8);
    const sim::Renderer renderer(rig, sim::load_scene(rig));
    // The same frames both ways (the renderer is seeded): only the files differ.
    for (const FrameFormat format : {FrameFormat::pgm, FrameFormat::png}) bench_recording(scene, renderer, format);
  }
  return 0;
}
