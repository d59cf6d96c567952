#include "app/commands.hpp"
#include "app/options.hpp"

#include <charconv>
#include <chrono>
#include <optional>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <numbers>
#include <thread>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/io.hpp"
#include "core/io_detail.hpp"
#include "core/kdtree.hpp"
#include "core/normals.hpp"
#include "core/outputs.hpp"
#include "core/sampling.hpp"
#include "core/stopwatch.hpp"
#include "reconstruct/calibrate.hpp"
#include "reconstruct/reconstruct.hpp"
#include "simplify/baselines.hpp"
#include "simplify/denoise.hpp"
#include "simplify/metrics.hpp"
#include "simplify/simplify.hpp"
#include "sim/camera.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"
#include "sim/rig.hpp"

namespace scanpipe::app {

void write_report(const std::string& path, const nlohmann::json& j) {
  if (path.empty()) return;
  const std::string text = j.dump(2) + "\n";
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, text.data(), text.size(), path); });
}

namespace {
using nlohmann::json;

json vec3(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }

std::vector<std::string> attribute_names(const PointCloud& c) {
  std::vector<std::string> names{"positions"};
  if (c.has_normals()) names.push_back("normals");
  if (!c.colors.empty()) names.push_back("colors");
  if (!c.intensity.empty()) names.push_back("intensity");
  if (!c.quality.empty()) names.push_back("quality");
  if (!c.pixels.empty()) names.push_back("pixels");
  if (!c.view_ids.empty()) names.push_back("view_ids");
  for (const auto& e : c.extras) names.push_back(e.name);
  return names;
}

json describe(const PointCloud& c) {
  const BoundingBox box = bounding_box(c.positions);
  json j{{"points", c.size()},
         {"bounding_box", {{"min", vec3(box.min)}, {"max", vec3(box.max)}, {"diagonal", box.diagonal()}}},
         {"attributes", attribute_names(c)},
         {"organized", c.organized()}};
  if (c.organized()) j["image"] = {{"width", c.width}, {"height", c.height}};
  return j;
}

// Files that can hold faces are read as meshes, so `info` and `convert` keep them.
Mesh read_any(const std::string& path) {
  switch (format_from_path(path)) {
    case FileFormat::Ply: return read_ply(path);
    case FileFormat::Off: return read_off(path);
    default: return Mesh{read_cloud(path), {}};
  }
}

struct OutputFormat {
  bool ascii = false;
  bool big_endian = false;
  WriteOptions options() const {
    WriteOptions o;
    o.binary = !ascii;
    o.big_endian = big_endian;
    return o;
  }
};

void add_output_format(CLI::App* sub, OutputFormat& f) {
  sub->add_flag("--ascii", f.ascii, "Write PLY/PCD as text instead of binary");
  sub->add_flag("--big-endian", f.big_endian, "Write binary PLY big endian");
}

bool sub_given(const CLI::Option* o) { return o && o->count() > 0; }

// Runs `step`; an Error it throws that names no file is said of `file`, the input the
// step works on (the libraries know parameters, not file names).
template <typename F>
auto about(const std::string& file, F&& step) -> decltype(step()) {
  try {
    return step();
  } catch (const Error& e) {
    if (!e.file().empty()) throw;
    throw Error(file, e.where(), e.problem());
  }
}

// "REC/view_007" names view 7 of REC (when it holds no manifest itself).
std::optional<std::pair<std::string, std::size_t>> view_folder(const std::string& dir) {
  namespace fs = std::filesystem;
  const fs::path p = fs::path(dir).lexically_normal();
  const std::string name = (p.filename().empty() ? p.parent_path() : p).filename().string();
  if (fs::exists(p / "manifest.json") || name.rfind("view_", 0) != 0) return std::nullopt;
  const std::string digits = name.substr(5);
  std::size_t view = 0;
  const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), view);
  if (digits.empty() || ec != std::errc() || end != digits.data() + digits.size())
    throw Error(dir, "", fmt::format("'{}' is neither a recording (no manifest.json) nor a view_NNN folder", name));
  return std::pair{(p.filename().empty() ? p.parent_path() : p).parent_path().string(), view};
}

// The decode pictures: into a new folder staged whole, or as three files staged into
// an existing one (never replacing the folder itself, which may hold other things).
DecodeMapFiles stage_maps(OutputSet& outs, const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::exists(dir, ec)) return DecodeMapFiles::in(outs.folder(dir));
  const DecodeMapFiles finals = DecodeMapFiles::in(dir);
  return {outs.file(finals.column), outs.file(finals.reasons), outs.file(finals.quality)};
}

// Options that belong to another method, or to a step not asked for, are refused:
// silently ignoring them would run something other than what was asked.
void reject_conflicts(const CLI::App& sub, const std::string& method, const std::string& mode, const std::string& refine) {
  auto given = [&](const char* name) { return sub.get_option(name)->count() > 0; };
  const int counts = given("--target") + given("--ratio") + given("--interval");
  if (counts > 1)
    throw CLI::ValidationError(given("--target") ? "--target" : "--ratio",
                               "give one of --target N or --ratio SHARE (DT is searched for) or --interval DT");
  const std::pair<const char*, const char*> owner[] = {
      {"--normal-std", "grid3d"}, {"--max-size", "hierarchy"}, {"--max-variation", "hierarchy"}, {"--seed", "random"},
      {"--mode", "kmeans"}, {"--init", "kmeans"}, {"--boundary", "kmeans"}, {"--refine", "kmeans"},
      {"--coverage-spacing", "kmeans"}, {"--repeat-split", "kmeans"}, {"--normal-tol", "kmeans"}, {"--count-fill", "kmeans"}, {"--refine-depth", "kmeans"},
      {"--coverage-grading", "kmeans"}};
  for (const auto& [name, m] : owner)
    if (given(name) && method != m) throw CLI::ValidationError(name, fmt::format("applies to --method {} only (this run: {})", m, method));
  // The coverage spacing and grading shape the coverage refinement only: the paper's
  // keeps at most four leaves whatever they say.
  const bool paper_refine = refine == "paper" || (refine.empty() && mode == "paper");
  for (const char* name : {"--coverage-spacing", "--coverage-grading"})
    if (given(name) && paper_refine)
      throw CLI::ValidationError(name, refine.empty() ? "applies to the coverage refinement, and --mode paper refines as the paper does: add --refine coverage"
                                                      : "applies to the coverage refinement only (this run: --refine paper)");
  if (given("--interval") && (method == "hierarchy" || method == "random"))
    throw CLI::ValidationError("--interval", fmt::format("the {} method takes no space interval", method));
  if ((given("--sigma-c") || given("--sigma-s")) && !given("--denoise"))
    throw CLI::ValidationError(given("--sigma-c") ? "--sigma-c" : "--sigma-s", "sets the bilateral filter: add --denoise");
  if ((given("--outlier-k") || given("--outlier-std")) && !given("--outliers"))
    throw CLI::ValidationError(given("--outlier-k") ? "--outlier-k" : "--outlier-std", "sets outlier removal: add --outliers");
}

struct SimplifyArgs {
  std::string in, out, report, mode = "default", init, boundary, refine;
  double interval = 0, normal_tol = SimplifyOptions{}.normal_tolerance, ratio = 0;
  std::size_t target = 0;
  bool repeat_split = false;
  double coverage_spacing = SimplifyOptions{}.coverage_spacing, coverage_grading = SimplifyOptions{}.coverage_grading;
  int refine_depth = 0;  // unset: the mode's
  double count_fill = -1;  // unset: the mode's
  std::size_t k = 16;
  std::string method = "kmeans";
  double normal_std = 0.4, max_variation = 0.1;
  std::size_t max_size = 32;
  std::uint64_t seed = 1;
  bool denoise = false, outliers = false;
  double sigma_c = 0, sigma_s = 0;
  std::size_t outlier_k = 16;
  double outlier_std = 2.0;
  OutputFormat format;
};

// The baselines through the same command, so comparisons need no other tool.
json run_baseline(const SimplifyArgs& a, const PointCloud& c, const json& pre, Context& ctx, OutputSet& outs,
                  const std::string& out, const std::string& report_path) {
  const auto t0 = SteadyClock::now();
  report(ctx.progress, a.method, 0);
  const double parameter = a.method == "hierarchy" ? static_cast<double>(a.max_size) : a.interval;
  const std::vector<std::uint32_t> kept = about(a.in, [&] {
    if (a.method == "voxel") return a.target > 0 ? voxel_grid_to_count(c, a.target) : voxel_grid(c, a.interval);
    if (a.method == "grid3d") {
      const Grid3dOptions o{a.interval, a.normal_std, 8};
      return a.target > 0 ? grid3d_lee_to_count(c, a.target, o) : grid3d_lee(c, o);
    }
    if (a.method == "hierarchy") {
      const HierarchyOptions o{a.max_size, a.max_variation};
      return a.target > 0 ? hierarchy_pauly_to_count(c, a.target, o) : hierarchy_pauly(c, o);
    }
    return random_subset(c, a.target, a.seed);
  });
  const double secs = seconds_since(t0);
  write_cloud(out, select(c, kept), a.format.options());
  json j{{"input", a.in},
         {"output", a.out},
         {"method", a.method},
         {"input_points", c.size()},
         {"kept", kept.size()},
         {"seconds", secs},
         {"summary", fmt::format("{} -> {} points ({:.1f}%) by the {} method in {:.3f} s", c.size(), kept.size(),
                                 100.0 * static_cast<double>(kept.size()) / static_cast<double>(c.size()), a.method, secs)}};
  if (a.target == 0) j["parameter"] = parameter;
  if (!pre.empty()) j["preprocessing"] = pre;
  write_report(report_path, j);
  outs.commit();
  return j;
}

}  // namespace

void add_info(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("info", "Describe a point cloud or mesh file: count, bounding box, attributes, organized or not");
  auto file = std::make_shared<std::string>();
  sub->add_option("FILE", *file, "A .ply, .pcd, .xyz or .off file")->required()->check(input_file());
  sub->callback([&ctx, file] {
    ctx.action = [file] {
      const Mesh m = read_any(*file);
      json j = describe(m.vertices);
      j["file"] = *file;
      if (!m.triangles.empty()) j["triangles"] = m.triangles.size();
      return j;
    };
  });
}

void add_convert(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("convert", "Convert between PLY, PCD, XYZ and OFF (chosen by extension); faces are kept where the output can hold them");
  auto in = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto fmt_opt = std::make_shared<OutputFormat>();
  sub->add_option("IN", *in, "Input file")->required()->check(input_file());
  sub->add_option("OUT", *out, "Output file")->required();
  add_output_format(sub, *fmt_opt);
  sub->callback([&ctx, in, out, fmt_opt] {
    ctx.action = [in, out, fmt_opt] {
      const FileFormat to = format_from_path(*out);
      OutputSet outs({*in});
      const std::string staged = outs.file(*out);
      const Mesh m = read_any(*in);
      if (!m.triangles.empty() && (to == FileFormat::Ply || to == FileFormat::Off))
        write_mesh(staged, m, fmt_opt->options());
      else
        write_cloud(staged, m.vertices, fmt_opt->options());
      outs.commit();
      return json{{"input", *in}, {"output", *out}, {"points", m.vertices.size()}, {"triangles", m.triangles.size()}};
    };
  });
}

void add_sample(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("sample", "Sample N points uniformly by area on a mesh, with exact face normals");
  struct Args {
    std::string mesh, out;
    SampleOptions opt;
    OutputFormat format;
  };
  auto a = std::make_shared<Args>();
  sub->add_option("MESH", a->mesh, "A .off or .ply mesh")->required()->check(input_file());
  sub->add_option("-n,--count", a->opt.count, "Number of points")->required()->check(positive_number());
  sub->add_option("-o,--output", a->out, "Output cloud (.ply, .pcd, .xyz)")->required();
  sub->add_option("--seed", a->opt.seed, "Random seed (same seed, same cloud)")->capture_default_str();
  sub->add_option("--noise", a->opt.noise_sigma, "Gaussian noise along the normal, in mesh units")
      ->check(non_negative_number())->capture_default_str();
  add_output_format(sub, a->format);
  sub->callback([&ctx, a] {
    ctx.action = [&ctx, a] {
      OutputSet outs({a->mesh});
      const std::string staged = outs.typed_file(a->out);
      report(ctx.progress, "sample", 0);
      const Mesh m = read_mesh(a->mesh);
      const PointCloud c = sample_mesh(m, a->opt);
      report(ctx.progress, "write", 0.9);
      write_cloud(staged, c, a->format.options());
      outs.commit();
      report(ctx.progress, "write", 1);
      json j = describe(c);
      j["mesh"] = a->mesh;
      j["output"] = a->out;
      j["triangles"] = m.triangles.size();
      return j;
    };
  });
}

void add_normals(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("normals",
      "Estimate normals: PCA over k neighbours (Hoppe 1992), oriented toward a viewpoint or by propagation; "
      "area-weighted pixel-grid normals (Max 1999) for organized scans, or a plane fit over a pixel window");
  struct Args {
    std::string in, out;
    NormalOptions opt;
    std::vector<double> viewpoint;
    bool no_orient = false, no_grid = false;
    OutputFormat format;
  };
  auto a = std::make_shared<Args>();
  sub->add_option("IN", a->in, "Input cloud")->required()->check(input_file());
  sub->add_option("-o,--output", a->out, "Output cloud")->required();
  sub->add_option("--k", a->opt.k, "Neighbours for PCA, including the point")->check(number_in(3, 1000))->capture_default_str();
  sub->add_option("--viewpoint", a->viewpoint, "Orient toward this point: x,y,z")->delimiter(',')->expected(3)->check(finite_number());
  sub->add_flag("--no-orient", a->no_orient, "Leave PCA normals unoriented");
  sub->add_flag("--no-grid", a->no_grid, "Use PCA even on organized scans");
  sub->add_option("--normal-window", a->opt.grid_radius,
                  "Organized scans: 0 (the pixel-grid triangles), auto (a plane fit over a pixel window as large as the scan's noise "
                  "needs) or a window radius in pixels")
      ->capture_default_str()
      ->transform(normal_window());
  add_output_format(sub, a->format);
  sub->callback([&ctx, a] {
    ctx.action = [&ctx, a] {
      OutputSet outs({a->in});
      const std::string staged = outs.typed_file(a->out);
      PointCloud c = read_cloud(a->in);
      if (a->viewpoint.size() == 3) a->opt.viewpoint = Eigen::Vector3d(a->viewpoint[0], a->viewpoint[1], a->viewpoint[2]);
      a->opt.orient = !a->no_orient;
      a->opt.use_grid = !a->no_grid;
      const auto t0 = SteadyClock::now();
      const bool grid = a->opt.use_grid && c.organized();
      int radius = 0;
      about(a->in, [&] { radius = estimate_normals(c, a->opt, ctx.progress); });
      const double secs = seconds_since(t0);
      write_cloud(staged, c, a->format.options());
      outs.commit();
      json j = describe(c);
      j["input"] = a->in;
      j["output"] = a->out;
      j["method"] = !grid ? "pca (Hoppe 1992)" : radius == 0 ? "grid (Max 1999)" : "grid window";
      if (grid) j["normal_window"] = radius;
      j["orientation"] = grid || a->opt.viewpoint ? "viewpoint" : a->opt.orient ? "propagation" : "none";
      j["seconds"] = secs;
      return j;
    };
  });
}

void add_simplify(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("simplify",
      "Adaptive simplification by k-means clustering (Shi, Liang & Liu 2011): a subset of the input points, "
      "sparse on flat areas, dense at sharp features, the border kept");
  using Args = SimplifyArgs;
  auto a = std::make_shared<Args>();
  sub->add_option("IN", a->in, "Input cloud (normals are estimated when missing)")->required()->check(input_file());
  sub->add_option("-o,--output", a->out, "Output cloud: the kept points with all their attributes")->required();
  sub->add_option("--interval", a->interval, "Space interval DT, a length in the cloud's units (paper, 3.1)")->check(positive_number());
  sub->add_option("--normal-tol", a->normal_tol,
                  fmt::format("Normal tolerance NT in radians, in (0, pi); default {:g}, in the range the paper recommends, 0.2-0.4 (3.3)",
                              SimplifyOptions{}.normal_tolerance))
      ->check(number_in(1e-9, std::numbers::pi - 1e-9))->capture_default_str();
  sub->add_option("--target", a->target, "Find DT so that the output has this many points (within 1%)")->check(positive_number());
  sub->add_option("--ratio", a->ratio, "Find DT so that the output keeps this share of the input: 0.1 or 10% (within 1%)")
      ->transform(share());
  sub->add_option("--mode", a->mode, "paper: every step as the paper wrote it; default: the options the bench found best")
      ->check(CLI::IsMember({"paper", "default"}))->capture_default_str();
  sub->add_option("--init", a->init, "Cluster initialization: marking (input order, paper) or grid (order-independent)")
      ->check(CLI::IsMember({"marking", "grid"}));
  sub->add_option("--boundary", a->boundary, "Boundary detector: paper (neighbour count), angle (tangent-plane gap) or none")
      ->check(CLI::IsMember({"paper", "angle", "none"}));
  sub->add_option("--refine", a->refine, "Refinement: paper (at most 4 leaves per deep cluster) or coverage")
      ->check(CLI::IsMember({"paper", "coverage"}));
  sub->add_option("--coverage-spacing", a->coverage_spacing,
                  "Coverage refinement: kept leaves of a refined cluster at least this times DT apart where its normals spread most")
      ->check(number_in(0.01, 1.99))->capture_default_str();
  sub->add_option("--coverage-grading", a->coverage_grading,
                  "Coverage refinement: a cluster whose leaves' normals spread by theta keeps them DT (NT / theta)^this apart, "
                  "within [--coverage-spacing, 1] DT; 0: --coverage-spacing throughout")
      ->check(number_in(0, 4))->capture_default_str();
  sub->add_option("--refine-depth", a->refine_depth,
                  fmt::format("Refine the initial clusters subdivided at least this deep; shallower ones keep every leaf (default "
                              "mode {}, paper mode 3: depth > 2)",
                              SimplifyOptions{}.refine_min_depth))
      ->check(number_in(1, 64));
  sub->add_flag("--repeat-split", a->repeat_split, "Repeat the boundary split while Eq. 13 holds (paper: once)");
  sub->add_option("--count-fill", a->count_fill,
                  fmt::format("With --target or --ratio: accept a run that keeps down to (1 - this) times the target and add the "
                              "missing points, each the member farthest from its cluster's kept points, or up to (1 + this / 3) "
                              "times and remove the surplus, each one of the closest pair in a cluster; 0: DT alone sets the "
                              "count (default mode {:g}, paper mode 0)",
                              SimplifyOptions{}.count_fill))
      ->check(number_in(0, 0.99));
  sub->add_option("--k", a->k, "Neighbours for normal estimation when the input has none")->check(number_in(3, 1000))->capture_default_str();
  sub->add_option("--method", a->method,
                  "kmeans (the paper's method) or a baseline: voxel (--interval = voxel side), grid3d (Lee 2001; "
                  "--interval = cell side), hierarchy (Pauly 2002), random (needs --target)")
      ->check(CLI::IsMember({"kmeans", "voxel", "grid3d", "hierarchy", "random"}))->capture_default_str();
  sub->add_option("--normal-std", a->normal_std, "grid3d: split cells while the normals' standard deviation exceeds this")
      ->check(positive_number())->capture_default_str();
  sub->add_option("--max-size", a->max_size, "hierarchy: largest cluster")->check(positive_number())->capture_default_str();
  sub->add_option("--max-variation", a->max_variation, "hierarchy: largest surface variation")->check(positive_number())->capture_default_str();
  sub->add_option("--seed", a->seed, "random: seed")->capture_default_str();
  sub->add_flag("--denoise", a->denoise, "Bilateral filtering along the normals before simplifying (Fleishman 2003)");
  sub->add_option("--sigma-c", a->sigma_c, "Bilateral spatial sigma (default: twice the median point spacing)")->check(positive_number());
  sub->add_option("--sigma-s", a->sigma_s, "Bilateral range sigma (default: the median point spacing)")->check(positive_number());
  sub->add_flag("--outliers", a->outliers, "Statistical outlier removal before simplifying");
  sub->add_option("--outlier-k", a->outlier_k, "Outlier removal: neighbours")->check(positive_number())->capture_default_str();
  sub->add_option("--outlier-std", a->outlier_std, "Outlier removal: standard deviations beyond the mean")->check(positive_number())->capture_default_str();
  sub->add_option("--report", a->report, "Write the run's report (Table 1 counts, Table 2 timings) as JSON");
  add_output_format(sub, a->format);
  sub->callback([&ctx, a, sub] {
    ctx.check = [a, sub] {
      reject_conflicts(*sub, a->method, a->mode, a->refine);
      const bool count = a->target > 0 || a->ratio > 0;
      if (sub->count("--count-fill") > 0 && !count)
        throw CLI::ValidationError("--count-fill", "applies to a target search: add --target N or --ratio SHARE");
      if (a->method == "random" && !count) throw CLI::ValidationError("--target", "the random method needs --target or --ratio");
      if ((a->method == "kmeans" || a->method == "voxel" || a->method == "grid3d") && !count && a->interval == 0)
        throw CLI::ValidationError("--interval", "give the space interval DT (--interval), a point count (--target) or a share (--ratio)");
    };
    ctx.action = [&ctx, a] {
      if (!a->report.empty() && std::filesystem::path(a->report).extension() != ".json")
        throw Error(a->report, "--report", "the report file must end in .json");
      OutputSet outs({a->in});
      const std::string out = outs.typed_file(a->out);
      const std::string report_path = a->report.empty() ? "" : outs.file(a->report);
      report(ctx.progress, "read", 0);
      PointCloud c = read_cloud(a->in);
      if (c.empty()) throw Error(a->in, "", "the cloud is empty: nothing to simplify");
      about(a->in, [&] { check_coordinates(c.positions); });
      json pre = json::object();
      if (a->outliers) {
        const auto kept = statistical_outlier_removal(c, {a->outlier_k, a->outlier_std});
        pre["outliers_removed"] = c.size() - kept.size();
        c = select(c, kept);
      }
      double normal_seconds = 0;
      if (!c.has_normals()) {
        const auto t0 = SteadyClock::now();
        NormalOptions no;
        no.k = a->k;
        about(a->in, [&] { estimate_normals(c, no, ctx.progress); });
        normal_seconds = seconds_since(t0);
      }
      if (a->denoise) {
        BilateralOptions bo = default_bilateral(c);
        if (a->sigma_c > 0) bo.sigma_c = a->sigma_c;
        if (a->sigma_s > 0) bo.sigma_s = a->sigma_s;
        bilateral_filter(c, bo, ctx.progress);
        pre["bilateral"] = {{"sigma_c", bo.sigma_c}, {"sigma_s", bo.sigma_s}};
      }
      if (a->ratio > 0) {
        a->target = std::max<std::size_t>(1, static_cast<std::size_t>(std::llround(a->ratio * static_cast<double>(c.size()))));
        pre["ratio"] = a->ratio;
      }
      if (a->method != "kmeans") return run_baseline(*a, c, pre, ctx, outs, out, report_path);
      SimplifyOptions o = a->mode == "paper" ? paper_options(a->interval, a->normal_tol)
                                             : default_options(a->interval, a->normal_tol);
      if (a->init == "marking") o.init = InitMode::Marking;
      if (a->init == "grid") o.init = InitMode::Grid;
      if (a->boundary == "paper") o.boundary = BoundaryMode::Paper;
      if (a->boundary == "angle") o.boundary = BoundaryMode::Angle;
      if (a->boundary == "none") o.boundary = BoundaryMode::None;
      if (a->refine == "paper") o.refine = RefineMode::Paper;
      if (a->refine == "coverage") o.refine = RefineMode::Coverage;
      o.repeat_boundary_split = a->repeat_split;
      o.coverage_spacing = a->coverage_spacing;
      o.coverage_grading = a->coverage_grading;
      if (a->refine_depth > 0) o.refine_min_depth = a->refine_depth;
      if (a->count_fill >= 0) o.count_fill = a->count_fill;
      TargetSearch search;
      const SimplifyResult r = about(a->in, [&] {
        return a->target > 0 ? simplify_kmeans_to_count(c, o, a->target, 0.01, &search, ctx.progress) : simplify_kmeans(c, o, ctx.progress);
      });
      if (a->target > 0) o.space_interval = search.space_interval;
      const auto& s = r.stats;
      const auto name = [](auto v, const char* a0, const char* a1, const char* a2) {
        return static_cast<int>(v) == 0 ? a0 : static_cast<int>(v) == 1 ? a1 : a2;
      };
      json j{{"input", a->in},
             {"output", a->out},
             {"mode", a->mode},
             {"options",
              {{"space_interval", o.space_interval},
               {"normal_tolerance", o.normal_tolerance},
               {"init", name(o.init, "marking", "grid", "")},
               {"boundary", name(o.boundary, "paper", "angle", "none")},
               {"refine", name(o.refine, "paper", "coverage", "")},
               {"repeat_boundary_split", o.repeat_boundary_split},
               {"min_neighbours", o.min_neighbours},
               {"alpha", o.alpha},
               {"delta", o.delta},
               {"coverage_spacing", o.coverage_spacing},
               {"coverage_grading", o.coverage_grading},
               {"refine_min_depth", o.refine_min_depth},
               {"count_fill", o.count_fill}}},
             {"table1",
              {{"input_points", s.input_points},
               {"initial_centroids", s.initial_centroids},
               {"boundary_clusters", s.boundary_clusters},
               {"boundary_splits", s.boundary_splits},
               {"clusters_after_boundary", s.clusters},
               {"leaves_after_subdivision", s.leaves},
               {"refined_clusters", s.refined_clusters},
               {"kept_after_refinement", s.kept - s.filled + s.trimmed},
               {"added_by_count_fill", s.filled},
               {"removed_by_count_fill", s.trimmed},
               {"max_depth", s.max_depth}}},
             {"table2_seconds",
              {{"normals", normal_seconds},
               {"initialization", s.seconds_initialization},
               {"boundary", s.seconds_boundary},
               {"subdivision", s.seconds_subdivision},
               {"refinement", s.seconds_refinement},
               {"total", s.seconds_total()}}},
             {"points_per_second", s.seconds_total() > 0 ? static_cast<double>(s.input_points) / s.seconds_total() : 0.0}};
      if (a->target > 0) j["target"] = {{"points", a->target}, {"evaluations", search.evaluations}, {"filled", s.filled}, {"trimmed", s.trimmed}};
      if (!pre.empty()) j["preprocessing"] = pre;
      WriteOptions wo = a->format.options();
      wo.comments = {"scanpipe simplify of " + a->in + " (" + a->mode + " mode)", "parameters " + j["options"].dump()};
      write_cloud(out, select(c, r.kept), wo);
      j["summary"] = fmt::format(
          "{} -> {} points ({:.1f}%) with DT = {:.6g}, NT = {:.3g} ({} mode)\n"
          "  initial centroids {}, boundary clusters {} (split {}), leaves after subdivision {}, kept {}{}\n"
          "  time: initialization {:.3f} s, boundary {:.3f} s, subdivision {:.3f} s, refinement {:.3f} s{}",
          s.input_points, s.kept, 100.0 * static_cast<double>(s.kept) / static_cast<double>(s.input_points),
          o.space_interval, o.normal_tolerance, a->mode, s.initial_centroids, s.boundary_clusters, s.boundary_splits,
          s.leaves, s.kept, s.filled > 0 ? fmt::format(" ({} of them by the count fill)", s.filled) : s.trimmed > 0 ? fmt::format(" (the count fill removed {})", s.trimmed) : "", s.seconds_initialization, s.seconds_boundary, s.seconds_subdivision, s.seconds_refinement,
          normal_seconds > 0 ? fmt::format(" (+ normals {:.3f} s)", normal_seconds) : "");
      write_report(report_path, j);
      outs.commit();
      return j;
    };
  });
}

void add_eval(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("eval",
      "The paper's error metrics of a simplification (sections 1.4-1.5): Delta_avg, Delta_max (distance of every "
      "original point to a triangulation of the simplified set) and sigma (spread of its edge lengths)");
  struct Args {
    std::string original, simplified, mesh_out, report;
    TriangulationOptions tri;
  };
  auto a = std::make_shared<Args>();
  sub->add_option("ORIGINAL", a->original, "The original cloud")->required()->check(input_file());
  sub->add_option("SIMPLIFIED", a->simplified, "The simplified cloud (normals estimated when missing)")->required()->check(input_file());
  sub->add_option("--k", a->tri.k, "Neighbours per triangulation umbrella")->check(number_in(3, 200))->capture_default_str();
  sub->add_option("--mesh-out", a->mesh_out, "Write the triangulation of the simplified set (.ply or .off) to look at");
  sub->add_option("--report", a->report, "Write the figures as JSON");
  sub->callback([&ctx, a] {
    ctx.action = [&ctx, a] {
      OutputSet outs({a->original, a->simplified});
      const std::string mesh_out = a->mesh_out.empty() ? "" : outs.typed_file(a->mesh_out);
      const std::string report_path = a->report.empty() ? "" : outs.file(a->report);
      const PointCloud original = read_cloud(a->original);
      PointCloud simplified = read_cloud(a->simplified);
      if (!simplified.has_normals()) about(a->simplified, [&] { estimate_normals(simplified, NormalOptions{}, ctx.progress); });
      const SimplificationError e = about(a->simplified, [&] { return simplification_error(original, simplified, a->tri, ctx.progress); });
      if (!mesh_out.empty()) write_mesh(mesh_out, Mesh{simplified, umbrella_triangulation(simplified, a->tri)});
      const double ratio = static_cast<double>(e.simplified_points) / static_cast<double>(e.original_points);
      json j{{"original", a->original},
             {"simplified", a->simplified},
             {"original_points", e.original_points},
             {"simplified_points", e.simplified_points},
             {"kept_share", ratio},
             {"triangles", e.triangles},
             {"diagonal", e.diagonal},
             {"delta_avg", e.delta_avg},
             {"delta_max", e.delta_max},
             {"signed_mean", e.signed_mean},
             {"sigma", e.sigma},
             {"edge_mean", e.edge_mean},
             {"sigma_over_mean", e.edge_mean > 0 ? e.sigma / e.edge_mean : 0.0},
             {"relative", {{"delta_avg", e.relative(e.delta_avg)}, {"delta_max", e.relative(e.delta_max)}, {"sigma", e.relative(e.sigma)}}},
             {"hole_share", e.hole_share}};
      j["summary"] = fmt::format(
          "{} of {} points kept ({:.1f}%), {} triangles\n"
          "  Delta_avg {:.6g} ({:.3e} of the diagonal), Delta_max {:.6g} ({:.3e})\n"
          "  sigma {:.6g} ({:.3e}; sigma/mean edge {:.3f}), originals beyond 1% of the diagonal: {:.2f}%",
          e.simplified_points, e.original_points, 100 * ratio, e.triangles, e.delta_avg, e.relative(e.delta_avg), e.delta_max,
          e.relative(e.delta_max), e.sigma, e.relative(e.sigma), e.edge_mean > 0 ? e.sigma / e.edge_mean : 0.0, 100 * e.hole_share);
      write_report(report_path, j);
      outs.commit();
      return j;
    };
  });
}

void add_sim(CLI::App& app, Context& ctx) {
  auto* sim = app.add_subcommand("sim", "The virtual scanner rig: render recordings, or serve frames as a GigE Vision camera");
  sim->require_subcommand(1);
  struct Args {
    std::string rig = sim::default_rig_path(), scene, out, format = "png";
    double scale = 0;
    int turntable = 0;
  };
  auto a = std::make_shared<Args>();
  add_sim_camera(sim, ctx);
  auto* render = sim->add_subcommand("render", "Render every view of the rig into a recording folder (frames, manifest, ground truth)");
  render->add_option("--rig", a->rig, "Rig file (YAML)")->capture_default_str()->check(input_file());
  render->add_option("--scene", a->scene, "Scene mesh (.off/.ply) instead of the rig's")->check(input_file());
  render->add_option("--scale", a->scale, "Mesh units to millimetres for --scene (CGAL's demo meshes are about 1 unit: try 100)")
      ->check(positive_number());
  render->add_option("--turntable", a->turntable, "A full turn of N equally spaced views instead of the rig's angles (8, 12 ...)")
      ->check(CLI::Range(1, 3600));
  render->add_option("--frame-format", a->format, "Frame files: png (40% the size) or pgm (what scan --record writes; faster to read)")
      ->capture_default_str()
      ->check(CLI::IsMember({"pgm", "png"}));
  render->add_option("-o,--output", a->out, "Recording folder")->required();
  render->callback([&ctx, a, render] {
    ctx.check = [render] {
      if (render->get_option("--scale")->count() > 0 && render->get_option("--scene")->count() == 0)
        throw CLI::ValidationError("--scale", "applies to a --scene mesh; a rig file's scene has its own scale key");
    };
    ctx.action = [&ctx, a] {
      std::vector<std::string> inputs{a->rig};
      if (!a->scene.empty()) inputs.push_back(a->scene);
      OutputSet outs(inputs);
      const std::string staged = outs.folder(a->out);
      sim::Rig rig = sim::load_rig(a->rig);
      if (!a->scene.empty()) rig.scene.mesh = a->scene;
      if (a->scale > 0) rig.scene.scale = a->scale;
      if (a->turntable > 0) sim::set_turntable_run(rig, a->turntable);
      const auto t0 = SteadyClock::now();
      const sim::Renderer ren(rig, sim::load_scene(rig));
      const Manifest m = sim::render_recording(ren, staged, ctx.progress, frame_format_from_name(a->format));
      outs.commit();  // the recording appears under its name complete, or not at all
      const double secs = seconds_since(t0);
      std::size_t frames = 0;
      for (const auto& v : m.views) frames += v.frames.size();
      json j{{"rig", a->rig}, {"output", a->out}, {"views", m.views.size()}, {"frames", frames}, {"triangles", ren.scene().triangles.size()},
             {"seconds", secs}};
      j["summary"] = fmt::format("rendered {} views x {} frames ({} triangles) into {} in {:.2f} s", m.views.size(),
                                 m.views.empty() ? 0 : m.views[0].frames.size(), ren.scene().triangles.size(), a->out, secs);
      return j;
    };
  });
}

// A measured response curve: numbers separated by blanks, commas or line breaks; '#'
// starts a comment. Errors name the file and line.
std::vector<double> read_response(const std::string& path) {
  const auto bytes = detail::read_file_bytes(path);
  const std::string text(bytes.data(), bytes.data() + bytes.size());
  std::vector<double> values;
  std::size_t line = 1;
  for (std::size_t i = 0; i < text.size();) {
    const char c = text[i];
    if (c == '\n') ++line;
    if (c == '#') {
      while (i < text.size() && text[i] != '\n') ++i;
      continue;
    }
    if (c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == ',') {
      ++i;
      continue;
    }
    std::size_t end = i;
    while (end < text.size() && !std::strchr(" \t\r\n,#", text[end])) ++end;
    const std::string token = text.substr(i, end - i);
    char* stop = nullptr;
    const double v = std::strtod(token.c_str(), &stop);
    if (stop != token.c_str() + token.size() || !std::isfinite(v))
      throw Error(path, fmt::format("line {}", line), fmt::format("'{}' is not a number", token));
    values.push_back(v);
    i = end;
  }
  if (values.empty()) throw Error(path, "", "no response levels");
  return values;
}

void add_reconstruct(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("reconstruct",
      "Decode one recorded view (phase shifting unwrapped by the Gray code or heterodyne beats, as its pattern set says) and triangulate it into an organized point cloud");
  struct Args {
    std::string dir, out, calib, response, maps;
    std::size_t view = 0;
    CLI::Option* view_option = nullptr;
    DecodeOptions decode;
    OutputFormat format;
  };
  auto a = std::make_shared<Args>();
  sub->add_option("VIEW_DIR", a->dir, "A recording folder, or one of its view_NNN folders")->required()->check(input_folder());
  sub->add_option("-o,--output", a->out, "Output cloud (.ply, .pcd, .xyz)")->required();
  a->view_option = sub->add_option("--view", a->view, "View of the recording (when VIEW_DIR is the recording)")->capture_default_str();
  sub->add_option("--calib", a->calib, "Calibration (from scanpipe calibrate) instead of the recording's")->check(input_file());
  sub->add_option("--min-contrast", a->decode.min_contrast, "Shadow: white - black below this (8-bit gray levels)")
      ->check(non_negative_number())->capture_default_str();
  sub->add_option("--min-modulation", a->decode.min_modulation, "Phase modulation below this is invalid (8-bit gray levels)")
      ->check(non_negative_number())->capture_default_str();
  sub->add_option("--gamma", a->decode.gamma, "Projector response exponent to undo before phase decoding")
      ->check(positive_number())->capture_default_str();
  sub->add_option("--response", a->response,
                  "Measured projector response: normalized camera intensities at evenly spaced projector levels 0..1 (a text file)")
      ->check(input_file())->excludes(sub->get_option("--gamma"));
  sub->add_option("--maps", a->maps, "Also write pictures of the decoding into this folder: column.png, reasons.png, quality.png");
  sub->add_flag("--local-fit", a->decode.local_fit,
                "Fit a plane to each pixel's agreeing 3x3 neighbours' columns: about a third of the noise, blurs detail under 3 pixels");
  add_output_format(sub, a->format);
  sub->callback([&ctx, a] {
    ctx.action = [&ctx, a] {
      namespace fs = std::filesystem;
      std::string rec = a->dir;
      std::size_t view = a->view;
      if (const auto named = view_folder(a->dir)) {
        if (sub_given(a->view_option)) throw CLI::ValidationError("--view", fmt::format("{} names a view already", a->dir));
        rec = named->first;
        view = named->second;
      }
      OutputSet outs({rec});
      const std::string out = outs.typed_file(a->out);
      const DecodeMapFiles maps = a->maps.empty() ? DecodeMapFiles{} : stage_maps(outs, a->maps);
      report(ctx.progress, "decode", 0);
      const auto t0 = SteadyClock::now();
      Manifest calibration;
      if (!a->calib.empty()) read_calibration(a->calib, calibration);
      if (!a->response.empty()) {
        a->decode.response = read_response(a->response);
        about(a->response, [&] { validate(a->decode); });
      }
      DecodedView decoded;
      const PointCloud c = reconstruct_view(rec, view, a->decode, a->calib.empty() ? nullptr : &calibration, &decoded);
      if (c.empty()) throw Error(rec, fmt::format("view {}", view), "no pixel decoded into a point: nothing to write (see the frames, or --maps)");
      const double secs = seconds_since(t0);
      write_cloud(out, c, a->format.options());
      if (!a->maps.empty()) write_decode_maps(decoded, maps);
      outs.commit();
      json j = describe(c);
      j["recording"] = rec;
      j["view"] = view;
      j["output"] = a->out;
      j["seconds"] = secs;
      // Every camera pixel by the reason it has (or has not) a column.
      const auto counts = decoded.reason_counts();
      json pixels = json::object();
      for (std::size_t r = 0; r < kReasons; ++r) pixels[reason_name(static_cast<Invalid>(r))] = counts[r];
      j["pixels"] = pixels;
      const double share = static_cast<double>(counts[0]) / static_cast<double>(decoded.reason.size());
      if (!a->maps.empty()) j["maps"] = a->maps;
      j["summary"] = fmt::format("view {} of {}: {} points ({} x {} pixels, {:.1f}% decoded; shadow {}, low modulation {}, saturated {}, "
                                 "disagreeing {}, isolated {}) in {:.2f} s -> {}",
                                 view, rec, c.size(), c.width, c.height, 100 * share, counts[1], counts[2], counts[3], counts[4],
                                 counts[5], secs, a->out);
      return j;
    };
  });
}

void add_calibrate(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("calibrate",
      "Calibrate camera and projector from a recording of a checkerboard under structured light (Moreno & Taubin 2012)");
  struct Args {
    std::string dir, out;
    CalibrationOptions opt;
  };
  auto a = std::make_shared<Args>();
  sub->add_option("DIR", a->dir, "A recording of board views (Gray code and phase rows too)")->required()->check(input_folder());
  sub->add_option("-o,--output", a->out, "calib.yaml (OpenCV FileStorage)")->required();
  sub->add_option("--corners-x", a->opt.corners_x, "Inner corners across the board")->check(number_in(2, 100))->capture_default_str();
  sub->add_option("--corners-y", a->opt.corners_y, "Inner corners down the board")->check(number_in(2, 100))->capture_default_str();
  sub->add_option("--square", a->opt.square, "Square size, mm")->check(positive_number())->capture_default_str();
  sub->add_flag("--projector-distortion", a->opt.projector_distortion, "Estimate radial distortion of the projector");
  sub->callback([&ctx, a] {
    ctx.action = [&ctx, a] {
      OutputSet outs({a->dir});
      const std::string staged = outs.file(a->out);
      report(ctx.progress, "calibrate", 0);
      const CalibrationResult r = calibrate_recording(a->dir, a->opt);
      write_calibration(staged, r);
      outs.commit();
      const auto& c = r.calibration;
      json j{{"recording", a->dir}, {"output", a->out}, {"views", r.views},
             {"camera", {{"fx", c.camera.K(0, 0)}, {"fy", c.camera.K(1, 1)}, {"cx", c.camera.K(0, 2)}, {"cy", c.camera.K(1, 2)}, {"rms_px", r.camera_rms}}},
             {"projector", {{"fx", c.projector.K(0, 0)}, {"fy", c.projector.K(1, 1)}, {"cx", c.projector.K(0, 2)}, {"cy", c.projector.K(1, 2)}, {"rms_px", r.projector_rms}}},
             {"baseline_mm", c.T.norm()}, {"stereo_rms_px", r.stereo_rms}};
      j["summary"] = fmt::format(
          "{} views: camera fx {:.2f} fy {:.2f} (reprojection RMS {:.3f} px), projector fx {:.2f} fy {:.2f} (RMS {:.3f} px), "
          "baseline {:.2f} mm (stereo RMS {:.3f} px) -> {}",
          r.views, c.camera.K(0, 0), c.camera.K(1, 1), r.camera_rms, c.projector.K(0, 0), c.projector.K(1, 1), r.projector_rms,
          c.T.norm(), r.stereo_rms, a->out);
      return j;
    };
  });
}

void add_calibrate_turntable(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("calibrate-turntable",
      "Calibrate the turntable's axis from a recording of a board standing on it at several angles, and write it into the calibration file");
  struct Args {
    std::string dir, calibration, out;
    CalibrationOptions opt;
  };
  auto a = std::make_shared<Args>();
  sub->add_option("DIR", a->dir, "A recording of the board at several turntable angles (config/turntable-board.yaml renders one)")
      ->required()->check(input_folder());
  sub->add_option("--calibration", a->calibration, "The camera's calibration (calib.yaml); the recording's own when not given")->check(input_file());
  sub->add_option("-o,--output", a->out, "The calibration with the axis added (may be --calibration itself)")->required();
  sub->add_option("--corners-x", a->opt.corners_x, "Inner corners across the board")->check(number_in(2, 100))->capture_default_str();
  sub->add_option("--corners-y", a->opt.corners_y, "Inner corners down the board")->check(number_in(2, 100))->capture_default_str();
  sub->add_option("--square", a->opt.square, "Square size, mm")->check(positive_number())->capture_default_str();
  sub->callback([&ctx, a] {
    ctx.action = [&ctx, a] {
      CalibrationResult c;
      if (a->calibration.empty()) c.calibration = read_manifest(a->dir);
      else c = read_calibration_result(a->calibration);
      OutputSet outs({a->dir});  // the output may replace --calibration: it is read above
      const std::string staged = outs.file(a->out);
      report(ctx.progress, "calibrate-turntable", 0);
      const TurntableCalibration r = calibrate_turntable(a->dir, c.calibration, a->opt);
      c.calibration.turntable = r.axis;
      write_calibration(staged, c);
      outs.commit();
      const auto& p = r.axis.point;
      const auto& d = r.axis.direction;
      json j{{"recording", a->dir}, {"output", a->out}, {"views", r.views}, {"axis_point", {p.x(), p.y(), p.z()}},
             {"axis_direction", {d.x(), d.y(), d.z()}}, {"recorded_deg", r.recorded_deg}, {"measured_deg", r.measured_deg},
             {"angle_rms_deg", r.angle_rms_deg}, {"axis_residual_mm", r.axis_residual}, {"direction_spread_deg", r.direction_spread_deg}};
      j["summary"] = fmt::format(
          "{} views: axis through ({:.2f}, {:.2f}, {:.2f}) mm along ({:.4f}, {:.4f}, {:.4f}); turns {:.4f} deg rms from the recorded angles, "
          "residual {:.3f} mm -> {}",
          r.views, p.x(), p.y(), p.z(), d.x(), d.y(), d.z(), r.angle_rms_deg, r.axis_residual, a->out);
      return j;
    };
  });
}

void print_human(const json& r) {
  if (r.contains("summary")) {
    std::cout << r["summary"].get<std::string>() << "\n";
    return;
  }
  for (const auto& [k, v] : r.items()) {
    if (v.is_object()) {
      std::cout << k << ":\n";
      for (const auto& [k2, v2] : v.items()) std::cout << "  " << k2 << ": " << (v2.is_string() ? v2.get<std::string>() : v2.dump()) << "\n";
    } else {
      std::cout << k << ": " << (v.is_string() ? v.get<std::string>() : v.dump()) << "\n";
    }
  }
}

}  // namespace scanpipe::app
