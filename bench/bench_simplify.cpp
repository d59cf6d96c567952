// The k-means simplification against its baselines and peers, at equal output size.
//
// For each cloud (sampled from CGAL demo meshes) and each share kept (10%, 3%), every
// method is run in target-count mode and scored with the paper's metrics (simplify/
// metrics.hpp): Delta_avg, Delta_max, sigma / mean edge, and the share of originals
// farther than 1% of the diagonal (holes). Then the paper's Table 2 per-step timings and
// the speed ratios against CGAL's hierarchy simplification and the voxel grid.
#include <CGAL/Simple_cartesian.h>
#include <CGAL/grid_simplify_point_set.h>
#include <CGAL/hierarchy_simplify_point_set.h>
#include <CGAL/property_map.h>

#include <cstdio>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <tuple>
#include <omp.h>

#include <nlohmann/json.hpp>

#include "afsr_metric.hpp"
#include "bench_common.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/io_detail.hpp"
#include "core/memory.hpp"
#include "core/sampling.hpp"
#include "simplify/baselines.hpp"
#include "simplify/metrics.hpp"
#include "simplify/simplify.hpp"

using namespace scanpipe;
using K = CGAL::Simple_cartesian<double>;
using Indexed = std::pair<K::Point_3, std::uint32_t>;
using nlohmann::json;

namespace {

std::vector<Indexed> cgal_points(const PointCloud& c) {
  std::vector<Indexed> v(c.size());
  for (std::size_t i = 0; i < c.size(); ++i) v[i] = {K::Point_3(c.positions[i].x(), c.positions[i].y(), c.positions[i].z()), static_cast<std::uint32_t>(i)};
  return v;
}
std::vector<std::uint32_t> kept_prefix(const std::vector<Indexed>& v, std::vector<Indexed>::const_iterator end) {
  std::vector<std::uint32_t> out;
  for (auto it = v.begin(); it != end; ++it) out.push_back(it->second);
  std::sort(out.begin(), out.end());
  return out;
}
std::vector<std::uint32_t> cgal_grid(const PointCloud& c, double eps) {
  auto v = cgal_points(c);
  auto end = CGAL::grid_simplify_point_set(v, eps, CGAL::parameters::point_map(CGAL::First_of_pair_property_map<Indexed>()));
  return kept_prefix(v, end);
}
std::vector<std::uint32_t> cgal_hierarchy(const PointCloud& c, unsigned size, double var) {
  auto v = cgal_points(c);
  auto end = CGAL::hierarchy_simplify_point_set(
      v, CGAL::parameters::point_map(CGAL::First_of_pair_property_map<Indexed>()).size(size).maximum_variation(var));
  return kept_prefix(v, end);
}

struct Method {
  std::string name;
  // Returns a parameterized run; `search` finds the parameter for a target count.
  std::function<std::vector<std::uint32_t>(const PointCloud&, std::size_t target, double& parameter)> to_count;
  std::function<std::vector<std::uint32_t>(const PointCloud&, double parameter)> run;
  std::shared_ptr<TargetSearch> search = nullptr;  // k-means: what its last target search did
};

double length0(const PointCloud& c, std::size_t target) {
  return bounding_box(c.positions).diagonal() / std::sqrt(2.0 * static_cast<double>(target));
}

// Paper mode, or `tried`: the default mode with one knob changed (bench_simplify --try
// KNOB=VALUE); DT and NT as given.
SimplifyOptions kmeans_options(bool paper, double dt, double nt, const SimplifyOptions& tried) {
  SimplifyOptions o = paper ? paper_options(dt, nt) : tried;
  o.space_interval = dt;
  o.normal_tolerance = nt;
  return o;
}

std::vector<Method> methods(double nt, const SimplifyOptions& tried) {
  std::vector<Method> m;
  auto kmeans = [nt, tried](const std::string& name, bool paper) {
    auto options = [nt, tried, paper](double dt) { return kmeans_options(paper, dt, nt, tried); };
    auto search = std::make_shared<TargetSearch>();
    return Method{name,
                  [options, search](const PointCloud& c, std::size_t target, double& p) {
                    auto r = simplify_kmeans_to_count(c, options(0), target, 0.01, search.get());
                    p = search->space_interval;
                    return r.kept;
                  },
                  [options](const PointCloud& c, double p) { return simplify_kmeans(c, options(p)).kept; }, search};
  };
  m.push_back(kmeans("k-means default", false));
  m.push_back(kmeans("k-means paper", true));
  m.push_back({"voxel grid",
               [](const PointCloud& c, std::size_t t, double& p) {
                 std::vector<std::uint32_t> out;
                 p = search_parameter_for_count([&](double x) { return (out = voxel_grid(c, x)).size(); }, t, 0.02, length0(c, t), -2);
                 return out;
               },
               [](const PointCloud& c, double p) { return voxel_grid(c, p); }});
  m.push_back({"3D grid (Lee 2001)",
               [](const PointCloud& c, std::size_t t, double& p) {
                 std::vector<std::uint32_t> out;
                 p = search_parameter_for_count([&](double x) { return (out = grid3d_lee(c, {x, 0.3, 8})).size(); }, t, 0.02, length0(c, t), -2);
                 return out;
               },
               [](const PointCloud& c, double p) { return grid3d_lee(c, {p, 0.3, 8}); }});
  m.push_back({"CGAL grid_simplify",
               [](const PointCloud& c, std::size_t t, double& p) {
                 std::vector<std::uint32_t> out;
                 p = search_parameter_for_count([&](double x) { return (out = cgal_grid(c, x)).size(); }, t, 0.02, length0(c, t), -2);
                 return out;
               },
               [](const PointCloud& c, double p) { return cgal_grid(c, p); }});
  m.push_back({"CGAL hierarchy_simplify",
               [](const PointCloud& c, std::size_t t, double& p) {
                 std::vector<std::uint32_t> out;
                 // Size first (integer, coarse), then the variation at that size (fine).
                 unsigned size = 1;
                 try {
                   const double s = search_parameter_for_count(
                       [&](double x) { size = std::max(1u, static_cast<unsigned>(std::lround(x))); return (out = cgal_hierarchy(c, size, 1.0 / 3)).size(); },
                       t, 0.02, static_cast<double>(c.size()) / static_cast<double>(t), -1);
                   p = std::lround(s);
                   return out;
                 } catch (const Error&) {
                 }
                 // The integer size jumps over the target: take the smallest size that gives
                 // too few points, then lower the variation until the count rises to it.
                 size = std::max(1u, static_cast<unsigned>(static_cast<double>(c.size()) / static_cast<double>(t) / 2));
                 while (cgal_hierarchy(c, size, 1.0 / 3).size() > t) ++size;
                 const double v = search_parameter_for_count([&](double x) { return (out = cgal_hierarchy(c, size, std::min(x, 1.0 / 3))).size(); },
                                                             t, 0.02, 1.0 / 3, -0.5);
                 p = size + std::min(v, 1.0 / 3) / 10;  // both, for the record
                 return out;
               },
               [](const PointCloud& c, double p) {
                 const unsigned size = static_cast<unsigned>(p);
                 const double frac = p - size;
                 return cgal_hierarchy(c, size, frac > 0 ? frac * 10 : 1.0 / 3);
               }});
  // The adaptive use of CGAL's hierarchy (the peer the paper's Eq. 3 claim is about): a
  // cluster size three times the mean (flat regions go coarse), the maximum variation
  // searched below its default for the count (curved regions go fine).
  m.push_back({"CGAL hierarchy adaptive",
               [](const PointCloud& c, std::size_t t, double& p) {
                 std::vector<std::uint32_t> out;
                 const unsigned size = std::max(2u, static_cast<unsigned>(3 * c.size() / t));
                 const double v = search_parameter_for_count([&](double x) { return (out = cgal_hierarchy(c, size, x)).size(); }, t, 0.02,
                                                              0.05, -0.5, nullptr, 1e-6, 1.0 / 3);
                 p = size + v;  // both in one number: the size is whole, the variation below 1
                 return out;
               },
               [](const PointCloud& c, double p) {
                 const double size = std::floor(p);
                 return cgal_hierarchy(c, static_cast<unsigned>(size), p - size);
               }});
  return m;
}

struct Cloud {
  std::string name, kind, set;  // set: "tuning" (defaults were chosen on it) or "validation" (never)
  PointCloud points;
};

struct Scores {
  SimplificationError own;  // umbrella triangulation (simplify/metrics.hpp)
  bench::AfsrError afsr;    // CGAL advancing front + AABB distances
};

// The default mode's ratios at one (cloud, share), by both instruments: Delta_avg against
// the best uniform method, Delta_max against the voxel grid, sigma/mean against the
// feature-adaptive peers (Lee's 3D grid, CGAL's hierarchy run adaptively).
struct Ratios {
  double avg, max, sigma_lee, sigma_hier;
};
Ratios ratios(const std::map<std::string, Scores>& s, const std::string& mode, bool afsr) {
  auto avg = [&](const std::string& n) { return afsr ? s.at(n).afsr.delta_avg : s.at(n).own.delta_avg; };
  auto max = [&](const std::string& n) { return afsr ? s.at(n).afsr.delta_max : s.at(n).own.delta_max; };
  auto som = [&](const std::string& n) {  // NaN when the method missed the count
    if (!s.count(n)) return std::numeric_limits<double>::quiet_NaN();
    return afsr ? s.at(n).afsr.sigma_over_mean : s.at(n).own.sigma / s.at(n).own.edge_mean;
  };
  const std::string m = "k-means " + mode;
  return {avg(m) / std::min(avg("voxel grid"), avg("CGAL grid_simplify")), max(m) / max("voxel grid"), som(m) / som("3D grid (Lee 2001)"),
          som(m) / som("CGAL hierarchy adaptive")};
}

void compare(const Cloud& cl, double share, double nt, const SimplifyOptions& tried, json& out, std::vector<std::string>& summary) {
  const std::size_t target = static_cast<std::size_t>(std::lround(share * static_cast<double>(cl.points.size())));
  std::printf("\n%s (%s, %s set), %zu points -> %zu (%.0f%%)\n", cl.name.c_str(), cl.kind.c_str(), cl.set.c_str(), cl.points.size(), target,
              share * 100);
  std::printf("  %-24s %7s %8s | %11s %11s %9s %7s | %11s %11s %9s\n", "method", "kept", "seconds", "Delta_avg/d", "Delta_max/d",
              "sigma/mean", "holes%", "AFSR avg/d", "AFSR max/d", "sigma/mean");
  std::map<std::string, Scores> scores;
  std::map<std::string, double> search_cost;  // target-count time / one run's
  std::map<std::string, int> search_runs;     // runs the target search made (the sample included)
  for (const auto& m : methods(nt, tried)) {
    double param = 0;
    std::vector<std::uint32_t> kept;
    double search_secs = 0;
    try {
      // The k-means searches are timed like their runs: warm (one search first, untimed,
      // as in a rig's process that simplifies cloud after cloud; the first call on a new
      // cloud also pays for its pages), the median of three. The peers' searches, slow, once.
      const bool kmeans = m.name.starts_with("k-means");
      if (kmeans) m.to_count(cl.points, target, param);
      search_secs = bench::median_seconds(kmeans ? 3 : 1, [&] { kept = m.to_count(cl.points, target, param); });
    } catch (const Error& e) {
      std::printf("  %-24s missed the target: %s\n", m.name.c_str(), e.what());
      continue;
    }
    const double secs = bench::median_seconds(3, [&] { m.run(cl.points, param); });
    search_cost[m.name] = search_secs / secs;
    if (m.search) search_runs[m.name] = m.search->evaluations;
    const PointCloud simplified = select(cl.points, kept);
    const Scores sc{simplification_error(cl.points, simplified), bench::afsr_error(cl.points, simplified)};
    scores[m.name] = sc;
    const auto& e = sc.own;
    std::printf("  %-24s %7zu %8.4f | %11.3e %11.3e %9.3f %7.3f | %11.3e %11.3e %9.3f\n", m.name.c_str(), kept.size(), secs,
                e.relative(e.delta_avg), e.relative(e.delta_max), e.sigma / e.edge_mean, 100 * e.hole_share, sc.afsr.delta_avg,
                sc.afsr.delta_max, sc.afsr.sigma_over_mean);
    out.push_back({{"cloud", cl.name}, {"kind", cl.kind}, {"set", cl.set}, {"points", cl.points.size()}, {"share", share},
                   {"method", m.name}, {"kept", kept.size()}, {"seconds", secs}, {"delta_avg_rel", e.relative(e.delta_avg)},
                   {"delta_max_rel", e.relative(e.delta_max)}, {"sigma_over_mean", e.sigma / e.edge_mean}, {"holes", e.hole_share},
                   {"afsr_delta_avg_rel", sc.afsr.delta_avg}, {"afsr_delta_max_rel", sc.afsr.delta_max},
                   {"afsr_sigma_over_mean", sc.afsr.sigma_over_mean}, {"afsr_triangles", sc.afsr.triangles}, {"search_seconds", search_secs}});
  }
  for (const char* n : {"k-means default", "k-means paper", "voxel grid", "CGAL grid_simplify"})
    if (!scores.count(n)) return;
  char line[512];
  for (bool afsr : {false, true}) {
    const Ratios d = ratios(scores, "default", afsr), p = ratios(scores, "paper", afsr);
    std::snprintf(line, sizeof line,
                  "%-10s %-13s %-8s %3.0f%% %-8s | %5.2f (%5.2f) | %5.2f (%5.2f) | %5.2f (%5.2f) | %5.2f (%5.2f) | %4.2f (%4.2f), %d (%d) runs",
                  cl.set.c_str(), cl.name.c_str(), cl.kind.c_str(), share * 100, afsr ? "AFSR" : "umbrella", d.avg, p.avg, d.max, p.max,
                  d.sigma_lee, p.sigma_lee, d.sigma_hier, p.sigma_hier, search_cost["k-means default"], search_cost["k-means paper"],
                  search_runs["k-means default"], search_runs["k-means paper"]);
    summary.emplace_back(line);
  }
}

// --samplings=N: the default mode, and the default with the --try knobs changed, scored by
// the umbrella instrument on N samplings of each model (seeds 1..N), against the voxel grid
// and CGAL's grid (best uniform, Delta_avg), the voxel grid (Delta_max) and Lee's 3D grid
// (sigma/mean), the means over the samplings per model and share, then over the set. One
// sampling's Delta_max moves with where its DT happens to land; a choice of default is
// made on these means over the tuning set (docs/simplification.md).
struct Model {
  std::string name, kind, set, mesh;
  std::size_t points;
};
// What a sampling's k-means result is measured against: the best uniform method's
// Delta_avg (voxel grid or CGAL's grid), the voxel grid's Delta_max, Lee's sigma/mean
// (NaN when Lee's method jumps over the count), all at the target count within 2%.
struct Reference {
  double avg, max, lee_sigma;
};
Reference reference(const PointCloud& c, std::size_t target) {
  auto score = [&](auto run) {
    std::vector<std::uint32_t> out;
    search_parameter_for_count([&](double x) { return (out = run(x)).size(); }, target, 0.02, length0(c, target), -2);
    return simplification_error(c, select(c, out));
  };
  const SimplificationError voxel = score([&](double x) { return voxel_grid(c, x); });
  const SimplificationError grid = score([&](double x) { return cgal_grid(c, x); });
  Reference r{std::min(voxel.delta_avg, grid.delta_avg), voxel.delta_max, std::numeric_limits<double>::quiet_NaN()};
  try {
    const SimplificationError e = score([&](double x) { return grid3d_lee(c, {x, 0.3, 8}); });
    r.lee_sigma = e.sigma / e.edge_mean;
  } catch (const Error&) {
  }
  return r;
}

int compare_samplings(const std::vector<Model>& models, int samplings, double nt, const SimplifyOptions& tried, bool changed) {
  std::vector<std::pair<std::string, SimplifyOptions>> variants{{"default", SimplifyOptions{}}};
  if (changed) variants.emplace_back("tried", tried);
  for (auto& [name, o] : variants) o.normal_tolerance = nt;
  std::printf("Means over %d samplings per model (umbrella instrument): Delta_avg / best uniform | Delta_max / voxel grid (worst "
              "sampling) | sigma/mean / Lee 3D grid\n", samplings);
  struct Sum { double avg = 0, max = 0, worst = 0, lee = 0; int n = 0, lee_n = 0; };
  std::map<std::tuple<std::string, std::string, double>, Sum> set_means;  // (set, variant, share)
  for (const auto& md : models) {
    const Mesh mesh = read_mesh(bench::data_file(md.mesh));
    for (double share : {0.10, 0.03}) {
      std::vector<Sum> sums(variants.size());
      for (int seed = 1; seed <= samplings; ++seed) {
        const PointCloud c = sample_mesh(mesh, {md.points, static_cast<std::uint64_t>(seed), 0.0});
        const std::size_t target = static_cast<std::size_t>(std::lround(share * static_cast<double>(c.size())));
        const Reference ref = reference(c, target);
        for (std::size_t v = 0; v < variants.size(); ++v) {
          const SimplificationError e = simplification_error(c, select(c, simplify_kmeans_to_count(c, variants[v].second, target, 0.01).kept));
          Sum& s = sums[v];
          s.avg += e.delta_avg / ref.avg;
          s.max += e.delta_max / ref.max;
          s.worst = std::max(s.worst, e.delta_max / ref.max);
          if (!std::isnan(ref.lee_sigma)) s.lee += e.sigma / e.edge_mean / ref.lee_sigma, ++s.lee_n;
          ++s.n;
        }
      }
      for (std::size_t v = 0; v < variants.size(); ++v) {
        const Sum& s = sums[v];
        std::printf("  %-10s %-13s %3.0f%% %-8s | %5.3f | %5.3f (%4.2f) | %5.3f\n", md.set.c_str(), md.name.c_str(), share * 100,
                    variants[v].first.c_str(), s.avg / s.n, s.max / s.n, s.worst, s.lee_n ? s.lee / s.lee_n : std::nan(""));
        Sum& m = set_means[{md.set, variants[v].first, -share}];
        m.avg += s.avg / s.n, m.max += s.max / s.n, ++m.n;
      }
      std::fflush(stdout);
    }
  }
  for (const auto& [key, m] : set_means)
    std::printf("  mean over the %-10s set, %3.0f%% %-8s | %5.3f | %5.3f\n", std::get<0>(key).c_str(), -std::get<2>(key) * 100,
                std::get<1>(key).c_str(), m.avg / m.n, m.max / m.n);
  return 0;
}

int write_report(const json& out) {
  const std::string text = out.dump(2) + "\n";
  detail::write_file_atomically("bench_simplify.json", [&](std::FILE* f) { detail::write_all(f, text.data(), text.size(), "bench_simplify.json"); });
  std::printf("\nwrote bench_simplify.json\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  scanpipe::keep_freed_memory();  // as the scanpipe command does
  bool quick = false, speed_only = false, tuning = true, validation = true, changed = false;
  int samplings = 0;
  double nt = 0.3;
  SimplifyOptions tried;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const std::string value = a.substr(a.rfind('=') + 1);
    if (a == "--quick") quick = true;
    else if (a == "--speed") speed_only = true;
    else if (a == "--tuning") validation = false;
    else if (a == "--validation") tuning = false;
    else if (a.starts_with("--nt=")) nt = std::stod(a.substr(5));
    else if (a.starts_with("--samplings=") && (samplings = std::atoi(value.c_str())) >= 1 && samplings <= 100) {
    }  // a count out of range is a usage error, below
    else if (a.starts_with("--try=coverage_spacing=")) tried.coverage_spacing = std::stod(value), changed = true;
    else if (a.starts_with("--try=count_fill=")) tried.count_fill = std::stod(value), changed = true;
    else if (a.starts_with("--try=refine_min_depth=")) tried.refine_min_depth = std::stoi(value), changed = true;
    else if (a.starts_with("--try=coverage_grading=")) tried.coverage_grading = std::stod(value), changed = true;
    else {
      std::fprintf(stderr, "usage: bench_simplify [--quick] [--speed | --tuning | --validation] [--nt=RADIANS] [--try=KNOB=VALUE]...\n"
                           "                      [--samplings=N (1-100): the default and the tried knobs, umbrella only, N samplings]\n"
                           "  knobs: coverage_spacing, coverage_grading, count_fill, refine_min_depth (the default mode's, changed)\n");
      return 2;
    }
  }
  omp_set_num_threads(2);
  // No default was chosen on the validation models (docs/simplification.md, "Tuning and validation").
  const std::size_t dragon_n = quick ? 100000 : 435545, validation_n = quick ? 60000 : 150000;
  std::vector<Model> models;
  if (tuning || speed_only) {
    models.push_back({"fandisk", "CAD", "tuning", "meshes/fandisk.off", 103570});
    models.push_back({"couplingdown", "CAD", "tuning", "meshes/couplingdown.off", 200000});
    models.push_back({"bunny", "organic", "tuning", "meshes/bunny00.off", 34834});
    models.push_back({"dragon", "organic", "tuning", "meshes/ChineseDragon-10kv.off", dragon_n});
  }
  if (validation && !speed_only)
    for (const char* m : {"anchor:CAD:anchor_dense", "blade:CAD:blade", "pinion:CAD:pinion", "mech-shark:CAD:mech-holes-shark",
                          "armadillo:organic:armadillo", "camel:organic:camel"}) {
      const std::string spec = m;
      const auto a = spec.find(':'), b = spec.rfind(':');
      models.push_back({spec.substr(0, a), spec.substr(a + 1, b - a - 1), "validation", "meshes/" + spec.substr(b + 1) + ".off", validation_n});
    }
  if (samplings > 0) return compare_samplings(models, samplings, nt, tried, changed);
  std::vector<Cloud> clouds;
  for (const auto& m : models) clouds.push_back({m.name, m.kind, m.set, sample_mesh(read_mesh(bench::data_file(m.mesh)), {m.points, 1, 0.0})});
  json out = json::array();
  std::vector<std::string> summary;
  if (!speed_only) {
    std::printf("Equal-count comparison (k-means searched to the target within 1%%, the others within 2%%), NT = %.2f, 2 threads\n", nt);
    for (const auto& cl : clouds)
      for (double share : {0.10, 0.03}) compare(cl, share, nt, tried, out, summary);
    std::printf("\nDefault mode (paper mode) ratios: Delta_avg / best uniform | Delta_max / voxel grid | sigma/mean / Lee 3D grid | "
                "sigma/mean / CGAL hierarchy adaptive | target search / one run, its runs (the sample included)\n");
    for (const auto& l : summary) std::printf("  %s\n", l.c_str());
  }

  // Table 2 columns and speed, at about 10% kept, on the dragon-like cloud and a 2M cloud.
  if (!speed_only && !(tuning && validation)) return write_report(out);  // one set: its quality only
  std::vector<Cloud> speed{{"dragon", "organic", "tuning", clouds[3].points},
                           {"fandisk 2M", "CAD", "tuning", sample_mesh(read_mesh(bench::data_file("meshes/fandisk.off")), {quick ? 400000u : 2000000u, 1, 0.0})}};
  std::printf("\nTable 2 columns (seconds, 2 threads; normals excluded), about 10%% kept\n");
  std::printf("  %-12s %-8s %9s %9s %9s %9s %9s %10s %8s %10s %10s %9s\n", "cloud", "mode", "points", "init", "boundary", "subdiv",
              "refine", "kept", "Mpts/s", "vs CGAL-h", "vs voxel", "search x");
  for (const auto& cl : speed) {
    const std::size_t target = cl.points.size() / 10;
    double vparam = 0;
    auto ms = methods(nt, tried);
    ms[2].to_count(cl.points, target, vparam);
    // CGAL's hierarchy at the target count when its search reaches it; else (and at 2M,
    // where the search costs minutes) at its default variation and the size n / target.
    double hparam = std::max(1.0, std::round(static_cast<double>(cl.points.size()) / static_cast<double>(target)));
    if (cl.points.size() <= 500000) {
      try {
        ms[5].to_count(cl.points, target, hparam);
      } catch (const Error&) {
      }
    }
    std::printf("  (CGAL hierarchy on %s: parameter %.3f keeps %zu)\n", cl.name.c_str(), hparam, ms[5].run(cl.points, hparam).size());
    const double t_voxel = bench::median_seconds(3, [&] { voxel_grid(cl.points, vparam); });
    const double t_cgal_h = bench::median_seconds(3, [&] { ms[5].run(cl.points, hparam); });
    for (bool paper : {false, true}) {
      TargetSearch s;
      const SimplifyOptions opt = kmeans_options(paper, 0, nt, tried);
      simplify_kmeans_to_count(cl.points, opt, target, 0.01, &s);  // warm, as above
      const double t_search = bench::median_seconds(3, [&] { simplify_kmeans_to_count(cl.points, opt, target, 0.01, &s); });
      SimplifyResult r;
      const SimplifyOptions o = kmeans_options(paper, s.space_interval, nt, tried);
      // One run at the DT found, and the default mode's count fill up to the target: the
      // count the peers are timed at.
      const double t = bench::median_seconds(3, [&] { r = o.count_fill > 0 ? simplify_kmeans_filled(cl.points, o, target) : simplify_kmeans(cl.points, o); });
      const auto& st = r.stats;
      std::printf("  %-12s %-8s %9zu %9.4f %9.4f %9.4f %9.4f %10zu %8.2f %10.2f %10.2f %9.2f\n", cl.name.c_str(), paper ? "paper" : "default",
                  cl.points.size(), st.seconds_initialization, st.seconds_boundary, st.seconds_subdivision, st.seconds_refinement, st.kept,
                  static_cast<double>(cl.points.size()) / t / 1e6, t_cgal_h / t, t_voxel / t, t_search / t);
      out.push_back({{"cloud", cl.name}, {"mode", paper ? "paper" : "default"}, {"points", cl.points.size()}, {"seconds", t},
                     {"init", st.seconds_initialization}, {"boundary", st.seconds_boundary}, {"subdivision", st.seconds_subdivision},
                     {"refinement", st.seconds_refinement}, {"kept", st.kept}, {"cgal_hierarchy_seconds", t_cgal_h},
                     {"voxel_seconds", t_voxel}, {"search_seconds", t_search}, {"search_evaluations", s.evaluations}});
    }
  }
  std::printf("  seconds: one run at the DT found (default mode: and its count fill to the target); vs CGAL-h / vs voxel: their time /\n"
              "  ours (>1: we are faster); search x: target-count time / one run\n");
  return write_report(out);
}
