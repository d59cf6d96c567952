// Registration options against the defaults, in the same run on the same views: the
// turntable sets of bench_registration (CGAL meshes rendered by the simulator and decoded,
// point noise of a share of the diagonal on every axis, the views' normals by the window
// fit chosen from their noise, priors 2-5 degrees and 1-2% of the diagonal off), each seed's
// noise and priors registered once with MultiviewOptions' defaults and once with the
// options given. Prints per mesh and method the mean rotation error per view (degrees), the
// mean translation error (% of the diagonal, at each view's centroid; view 0 held at its
// true pose, as the registration holds it), the mean seconds (of them: the setup and the
// pairs' ICP, and the final pass), and the time against the defaults'. It is how
// docs/registration.md weighs a change of option before it becomes a default: on the
// meshes it was tuned on and on others.
//
//   bench_registration_options [--seeds=N] [--renders=K] [--views=N] [--noise=SHARE] [--scale=S] name=value... mesh...
//
// --renders=K: the seeds spread over K renders of the run, each with its own draw of the
// camera's sensor noise (seed s on render s mod K; N a multiple of K), as a set's error
// moves with that draw; each render's own means are printed too.
//
// e.g. bench_registration_options --seeds=8 final_samples=14000 meshes/fandisk.off meshes/bunny00.off
// (mesh paths relative to the data folder; --scale: the mesh's units to mm, 100 by default,
// 0.66 for the armadillo).
#include <charconv>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "bench_rig.hpp"
#include "core/error.hpp"
#include "core/memory.hpp"
#include "registration/multiview.hpp"
#include "registration_sets.hpp"

using namespace scanpipe;

namespace {

using Setter = std::function<void(MultiviewOptions&, double)>;
struct Settable {
  bool count;  // a whole number (samples, refreshes), not a share or an angle
  Setter set;
};

// The options a run may set, by their names in MultiviewOptions; the registration checks
// their ranges itself.
const std::map<std::string, Settable>& settable() {
  static const std::map<std::string, Settable> s{
      {"final_samples", {true, [](MultiviewOptions& o, double v) { o.final_samples = static_cast<std::size_t>(v); }}},
      {"final_refreshes", {true, [](MultiviewOptions& o, double v) { o.final_refreshes = static_cast<int>(v); }}},
      {"final_symmetry", {false, [](MultiviewOptions& o, double v) { o.final_symmetry = v; }}},
      {"final_crease_turn_deg", {false, [](MultiviewOptions& o, double v) { o.final_crease_turn_deg = v; }}},
      {"global_samples", {true, [](MultiviewOptions& o, double v) { o.global_samples = static_cast<std::size_t>(v); }}},
      {"global_iterations", {true, [](MultiviewOptions& o, double v) { o.global_iterations = static_cast<int>(v); }}},
      {"global_convergence", {false, [](MultiviewOptions& o, double v) { o.global_convergence = v; }}},
      {"global_acceleration", {true, [](MultiviewOptions& o, double v) { o.global_acceleration = static_cast<std::size_t>(v); }}},
      {"candidate_share", {false, [](MultiviewOptions& o, double v) { o.candidate_share = v; }}},
      {"max_pairs_per_view", {true, [](MultiviewOptions& o, double v) { o.max_pairs_per_view = static_cast<std::size_t>(v); }}},
      {"window_plane_turn_deg", {false, [](MultiviewOptions& o, double v) { o.window_plane_turn_deg = v; }}},
      {"pair_normal_agreement_deg", {false, [](MultiviewOptions& o, double v) { o.pair_normal_agreement_deg = v; }}},
      {"uncertainty_cell", {false, [](MultiviewOptions& o, double v) { o.uncertainty_cell = v; }}},
      {"pairwise.max_points", {true, [](MultiviewOptions& o, double v) { o.pairwise.max_points = static_cast<std::size_t>(v); }}},
      {"pairwise.convergence", {false, [](MultiviewOptions& o, double v) { o.pairwise.convergence = v; }}},
      {"check_from_placement", {true, [](MultiviewOptions& o, double v) { o.check_from_placement = v != 0; }}},
      {"symmetric", {true, [](MultiviewOptions& o, double v) { o.symmetric = v != 0; }}},
  };
  return s;
}

bool parse_number(const std::string& text, double& value) {
  const char* end = text.data() + text.size();
  const auto r = std::from_chars(text.data(), end, value);
  return r.ec == std::errc() && r.ptr == end;
}

// Mean errors and seconds over the seeds.
struct Mean {
  double deg = 0, translation = 0, seconds = 0, pairwise_seconds = 0, final_seconds = 0;
  void add(const bench::Errors& e, const MultiviewResult& r, int seeds) {
    deg += e.mean_deg / seeds;
    translation += e.mean_translation / seeds;
    seconds += r.seconds / seeds;
    pairwise_seconds += r.pairwise_seconds / seeds;
    final_seconds += r.final_seconds / seeds;
  }
};

// The mean over all seeds from each render's: every render has as many seeds.
Mean over_renders(const std::vector<Mean>& by_render) {
  Mean m;
  const double n = static_cast<double>(by_render.size());
  for (const Mean& r : by_render) {
    m.deg += r.deg / n;
    m.translation += r.translation / n;
    m.seconds += r.seconds / n;
    m.pairwise_seconds += r.pairwise_seconds / n;
    m.final_seconds += r.final_seconds / n;
  }
  return m;
}

void print(const std::string& mesh, const std::string& method, const Mean& m, double default_seconds) {
  std::printf("%-18s %-34s %9.4f %9.4f %8.3f %10.3f %8.3f %8.2fx\n", mesh.c_str(), method.c_str(), m.deg, 100 * m.translation, m.seconds,
              m.pairwise_seconds, m.final_seconds, m.seconds / default_seconds);
}

int usage(const std::string& problem) {
  std::fprintf(stderr, "bench_registration_options: %s\nusage: bench_registration_options [--seeds=N] [--renders=K] [--views=N] [--noise=SHARE] [--scale=S] name=value... mesh...\noptions:",
               problem.c_str());
  for (const auto& [name, setter] : settable()) std::fprintf(stderr, " %s", name.c_str());
  std::fprintf(stderr, "\n");
  return 2;
}

// What one run compares: the sets (views, noise, seeds over renders, the mesh's scale) and
// the options changed from the defaults.
struct Run {
  int seeds = 4, views = 8, renders = 1;
  double scale = bench::cgal_mesh_scale;
  bench::Noise noise;
  MultiviewOptions variant;
  std::string changed;  // the options as given, for the printout
  std::vector<std::string> meshes;
};

// The command line into `run`; returns 0, or usage()'s exit code.
int parse(int argc, char** argv, Run& run) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto eq = a.find('=');
    double v = 0;
    if (eq == std::string::npos) {
      run.meshes.push_back(a);
      continue;
    }
    const std::string name = a.substr(0, eq), value = a.substr(eq + 1);
    if (!parse_number(value, v)) return usage("'" + value + "' (of " + name + ") is not a number");
    if (name == "--seeds" || name == "--views" || name == "--renders") {
      if (v != static_cast<int>(v) || v < (name == "--views" ? 3 : 1) || v > 1000) return usage(name + ": '" + value + "' is not a count in range");
      (name == "--seeds" ? run.seeds : name == "--views" ? run.views : run.renders) = static_cast<int>(v);
    } else if (name == "--noise") {
      if (!(v >= 0 && v < 0.1)) return usage("--noise: '" + value + "' is not a share of the diagonal in [0, 0.1)");
      run.noise.share = v;
    } else if (name == "--scale") {
      if (!(v > 0)) return usage("--scale: '" + value + "' is not positive");
      run.scale = v;
    } else if (const auto it = settable().find(name); it != settable().end()) {
      if (v < 0) return usage(name + ": '" + value + "' is negative");
      if (it->second.count && v != static_cast<double>(static_cast<long long>(v))) return usage(name + ": '" + value + "' is not a whole number");
      if (name == "symmetric" && v > 1) return usage("symmetric: '" + value + "' is not 0 (point to plane) or 1 (symmetric)");
      if (name == "check_from_placement" && v > 1) return usage("check_from_placement: '" + value + "' is not 0 (every pair from the priors) or 1");
      it->second.set(run.variant, v);
      run.changed += (run.changed.empty() ? "" : " ") + a;
    } else {
      return usage("'" + name + "' is no option this bench sets");
    }
  }
  if (run.meshes.empty()) return usage("no mesh given");
  if (run.changed.empty()) return usage("no option given: nothing to compare with the defaults");
  if (run.seeds % run.renders != 0) return usage("--renders: the seeds must share the renders evenly (a multiple of them)");
  return 0;
}

// One mesh's sets registered both ways, each render's means and the whole run's printed.
// `warm_up`: one untimed registration first (a process's first meets cold caches and
// fresh pages). Returns false when a registration failed (reported).
bool compare(const std::string& mesh, const Run& run, bool warm_up) {
  const sim::Rig rig = bench::turntable_rig(mesh, run.views, true, run.scale);
  const std::vector<bench::TurntableSet> sets = bench::rendered_turntables(rig, "/tmp/scanpipe-bench-registration-options", run.renders);
  std::vector<Mean> defaults(static_cast<std::size_t>(run.renders)), theirs(static_cast<std::size_t>(run.renders));
  const int seeds_per_render = run.seeds / run.renders;
  if (warm_up) {
    std::vector<PointCloud> noisy;
    std::vector<Eigen::Isometry3d> priors;
    bench::noisy_set(sets[0].clean, sets[0].truth, run.noise, sets[0].diag, 0, -1, noisy, priors);
    try {
      register_views(noisy, priors);
    } catch (const Error&) {  // reported by the timed runs below, where it fails again
    }
  }
  for (int seed = 0; seed < run.seeds; ++seed) {
    const std::size_t render = static_cast<std::size_t>(seed % run.renders);
    const bench::TurntableSet& set = sets[render];
    std::vector<PointCloud> noisy;
    std::vector<Eigen::Isometry3d> priors;
    bench::noisy_set(set.clean, set.truth, run.noise, set.diag, seed, -1, noisy, priors);
    try {
      // In turns which runs first, so that neither always meets cold caches.
      MultiviewResult a, b;
      if (seed % 2 == 0) a = register_views(noisy, priors), b = register_views(noisy, priors, run.variant);
      else b = register_views(noisy, priors, run.variant), a = register_views(noisy, priors);
      defaults[render].add(bench::errors(set.truth, bench::estimated_poses(a), noisy, set.diag), a, seeds_per_render);
      theirs[render].add(bench::errors(set.truth, bench::estimated_poses(b), noisy, set.diag), b, seeds_per_render);
    } catch (const Error& e) {
      std::fprintf(stderr, "bench_registration_options: %s, seed %d: %s\n", mesh.c_str(), seed, e.what());
      return false;
    }
  }
  const Mean all_defaults = over_renders(defaults);
  print(std::filesystem::path(mesh).stem().string(), "defaults", all_defaults, all_defaults.seconds);
  print("", run.changed, over_renders(theirs), all_defaults.seconds);
  if (run.renders > 1) {
    const auto by_render = [&](const std::string& method, const std::vector<Mean>& m) {
      std::printf("%-18s %s by render (deg / t %%):", "", method.c_str());
      for (const Mean& r : m) std::printf(" %.4f / %.4f", r.deg, 100 * r.translation);
      std::printf("\n");
    };
    by_render("defaults", defaults);
    by_render(run.changed, theirs);
  }
  std::fflush(stdout);
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  keep_freed_memory();  // as the scanpipe command does
  Run run;
  if (const int code = parse(argc, argv, run)) return code;
  std::printf("%d views, point noise %.3g%% of the diagonal per axis, priors 2-5 deg and 1-2%% off, %d seeds over %d render(s) of the sensor "
              "noise; the defaults against %s\n", run.views, 100 * run.noise.share, run.seeds, run.renders, run.changed.c_str());
  std::printf("%-18s %-34s %9s %9s %8s %10s %8s %9s\n", "mesh", "method", "mean deg", "mean t %", "seconds", "pairwise s", "final s", "time/def");
  try {
    for (const std::string& mesh : run.meshes)
      if (!compare(mesh, run, &mesh == &run.meshes.front())) return 1;
  } catch (const Error& e) {
    std::fprintf(stderr, "bench_registration_options: %s\n", e.what());
    return 1;
  }
  return 0;
}
