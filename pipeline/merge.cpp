#include "pipeline/merge.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <unordered_set>

#include <fmt/format.h>

#include "core/config.hpp"
#include "core/error.hpp"
#include "core/io_detail.hpp"
#include "core/normals.hpp"
#include "core/recording.hpp"
#include "core/stopwatch.hpp"
#include "reconstruct/reconstruct.hpp"
#include "simplify/denoise.hpp"

namespace scanpipe {

namespace {
void ensure_normals(PointCloud& c) {
  if (c.has_normals()) return;
  NormalOptions no;
  no.viewpoint = Eigen::Vector3d::Zero();  // a view's points are in its camera's frame
  estimate_normals(c, no);
}

PointCloud fuse(const std::vector<PointCloud>& views, const std::vector<ViewPose>& poses) {
  std::vector<std::size_t> start{0};  // each view's first point in the merge
  bool quality = true;                // only when every view carries it (a partial column would not line up)
  for (const auto& c : views) {
    start.push_back(start.back() + c.size());
    quality = quality && c.quality.size() == c.size();
  }
  PointCloud out;
  out.positions.resize(start.back());
  out.normals.resize(start.back());
  out.view_ids.resize(start.back());
  if (quality) out.quality.resize(start.back());
  for (std::size_t v = 0; v < views.size(); ++v) {
    const Eigen::Isometry3d& T = poses[v].world_from_view;
    const PointCloud& c = views[v];
    const long n = static_cast<long>(c.size());
#pragma omp parallel for schedule(static)
    for (long i = 0; i < n; ++i) {
      const std::size_t j = start[v] + static_cast<std::size_t>(i);
      out.positions[j] = T * c.positions[static_cast<std::size_t>(i)];
      out.normals[j] = T.linear() * c.normals[static_cast<std::size_t>(i)];
      out.view_ids[j] = static_cast<int>(v);
    }
    if (quality) std::copy(c.quality.begin(), c.quality.end(), out.quality.begin() + static_cast<long>(start[v]));
  }
  return out;
}

double largest_view_spacing(const std::vector<PointCloud>& views) {
  const auto largest = std::max_element(views.begin(), views.end(), [](const PointCloud& a, const PointCloud& b) { return a.size() < b.size(); });
  return median_spacing(*largest);
}

// MergeOptions::min_quality: the cubes of side `cover` that hold a point at or above the
// quality, then every point below it in or next to such a cube moved to r.left_out.
void leave_out_low_quality(MergeResult& r, double min_quality, double cover) {
  PointCloud& m = r.merged;
  if (min_quality <= 0 || m.quality.size() != m.size() || m.empty()) return;
  const BoundingBox box = bounding_box(m.positions);
  check_grid_cells(box, cover, "quality_cover");
  // Cells offset by one, so that the neighbours of the first are not negative.
  const auto cell = [&](const Eigen::Vector3d& p) { return Eigen::Array3i(grid_cell(p, box.min, cover) + 1); };
  // A view's points come in pixel order, so neighbours in the list mostly share a cube:
  // each run of one cube is inserted once.
  std::unordered_set<std::uint64_t> good;
  std::uint64_t last = UINT64_MAX;
  for (std::size_t i = 0; i < m.size(); ++i)
    if (m.quality[i] >= min_quality) {
      const std::uint64_t k = cell_key(cell(m.positions[i]));
      if (k != last) good.insert(k), last = k;
    }
  // Covered: a good point in the point's own cube (looked at first) or one of the 26 around
  // it; the answer is kept for the next point in the same cube.
  std::uint64_t asked = UINT64_MAX;
  bool answer = false;
  const auto covered = [&](const Eigen::Vector3d& p) {
    const Eigen::Array3i c = cell(p);
    const std::uint64_t k = cell_key(c);
    if (k == asked) return answer;
    asked = k;
    answer = good.count(k) > 0;
    for (int dz = -1; dz <= 1 && !answer; ++dz)
      for (int dy = -1; dy <= 1 && !answer; ++dy)
        for (int dx = -1; dx <= 1 && !answer; ++dx) answer = good.count(cell_key(c + Eigen::Array3i(dx, dy, dz))) > 0;
    return answer;
  };
  std::vector<std::uint32_t> kept, dropped;
  kept.reserve(m.size());
  for (std::size_t i = 0; i < m.size(); ++i)
    (m.quality[i] < min_quality && covered(m.positions[i]) ? dropped : kept).push_back(static_cast<std::uint32_t>(i));
  if (dropped.empty()) return;
  for (const std::uint32_t i : dropped) {
    r.left_out.positions.push_back(m.positions[i]);
    r.left_out.view_ids.push_back(m.view_ids[i]);
  }
  keep_selected(m, kept);
}

// The kept points onto the views' mean surface: sigma_c one spacing (a single view's, the
// largest's), so that the mean is taken where the surface's curvature has not yet bent it
// away (wider measured worse on the built-in part's fillets), sigma_s two, and normals
// within 45 degrees. The merge's grid for it is built here, after the simplification
// rather than beside it: on the default recording's merge, the simplification took
// 0.39-0.41 s alone against 0.51 s beside the build, which then took 0.04-0.07 s on both
// cores (three replays each). docs/pipeline.md has the figures.
void fuse_kept(MergeResult& r, double spacing) {
  const ProjectionReference reference(r.merged, 2 * spacing);
  bilateral_project(r.reduced, reference, {spacing, 2 * spacing, 1}, std::cos(std::numbers::pi / 4));
}

// Runs `step` and adds its wall time to `seconds`.
template <class Step>
void timed(double& seconds, Step&& step) {
  const auto t0 = SteadyClock::now();
  step();
  seconds += seconds_since(t0);
}

// The k-means simplification of the merge, at the interval or the count asked for.
void simplify_merged(MergeResult& r, const MergeOptions& o, const Progress& progress) {
  SimplifyOptions so = default_options(1, o.normal_tolerance);
  SimplifyResult s;
  if (o.space_interval > 0) {
    so.space_interval = o.space_interval;
    s = simplify_kmeans(r.merged, so, progress);
  } else {
    const std::size_t target = o.target > 0 ? o.target : static_cast<std::size_t>(o.ratio * static_cast<double>(r.merged.size()));
    TargetSearch search;
    // A share of a merge is a rough figure: within 5% rather than the search's usual 1%.
    s = simplify_kmeans_to_count(r.merged, so, std::max<std::size_t>(target, 1), 0.05, &search, progress);
    so.space_interval = search.space_interval;
  }
  r.space_interval = so.space_interval;
  r.simplify = s.stats;
  r.reduced = select(r.merged, s.kept);
  r.kept = std::move(s.kept);
}

// The views fused into one cloud at their poses, simplified, and the kept points fused.
void merge_and_reduce(MergeResult& r, const std::vector<PointCloud>& views, const MergeOptions& o, const Progress& progress) {
  if (!(o.min_quality >= 0) || !std::isfinite(o.min_quality))
    throw Error("", "min_quality", fmt::format("must be a finite quality of 0 or more, got {:g}", o.min_quality));
  if (!(o.quality_cover > 0) || !std::isfinite(o.quality_cover))
    throw Error("", "quality_cover", fmt::format("must be a positive number of spacings, got {:g}", o.quality_cover));
  MergeSeconds& t = r.seconds;
  timed(t.transform, [&] { r.merged = fuse(views, r.registration.poses); });
  double spacing = 0;
  timed(t.low_quality, [&] {
    spacing = largest_view_spacing(views);
    leave_out_low_quality(r, o.min_quality, o.quality_cover * spacing);
  });
  timed(t.simplify, [&] { simplify_merged(r, o, progress); });
  if (o.fuse_kept) timed(t.fuse, [&] { fuse_kept(r, spacing); });
}
}  // namespace

MergeResult merge_views(std::vector<PointCloud> views, const std::vector<Eigen::Isometry3d>& poses, const MergeOptions& o, const Progress& progress) {
  if (views.empty()) throw Error("", "views", "nothing to merge");
  if (poses.size() != views.size()) throw Error("", "poses", fmt::format("{} poses for {} views", poses.size(), views.size()));
  for (auto& v : views) {
    // A view's own organization and extras do not survive a merge; positions, normals and
    // quality do.
    PointCloud kept;
    kept.positions = std::move(v.positions);
    kept.normals = std::move(v.normals);
    kept.quality = std::move(v.quality);
    v = std::move(kept);
    ensure_normals(v);
  }
  MergeResult r;
  if (o.without_prior && views.size() > 1) {
    r.coarse = coarse_priors(views, o.coarse, o.coarse_reach, progress);
    r.registration = register_views(views, r.coarse.world_from_view, o.registration, progress);
  } else if (o.register_views && views.size() > 1) {
    r.registration = register_views(views, poses, o.registration, progress);
  } else {
    for (const auto& p : poses) r.registration.poses.push_back({p, 0, 0});
  }
  merge_and_reduce(r, views, o, progress);
  return r;
}

MergeResult merge_registered(const std::vector<PointCloud>& views, MultiviewResult registration, const MergeOptions& o, const Progress& progress) {
  if (views.empty()) throw Error("", "views", "nothing to merge");
  if (registration.poses.size() != views.size())
    throw Error("", "registration", fmt::format("{} poses for {} views", registration.poses.size(), views.size()));
  for (std::size_t v = 0; v < views.size(); ++v)
    if (!views[v].has_normals()) throw Error("", fmt::format("view {}", v), "needs normals");
  MergeResult r;
  r.registration = std::move(registration);
  merge_and_reduce(r, views, o, progress);
  return r;
}

void recording_views(const std::string& dir, std::vector<PointCloud>& views, std::vector<Eigen::Isometry3d>& poses, const Progress& progress) {
  const Manifest m = read_manifest(dir);
  for (std::size_t v = 0; v < m.views.size(); ++v) {
    PointCloud c = reconstruct_view(dir, v);  // with its normals, toward its camera
    views.push_back(std::move(c));
    // The manifest's pose maps the scene into the camera: the view's world_from_view is its inverse.
    poses.emplace_back(Eigen::Isometry3d(m.views[v].pose).inverse());
    report(progress, "reconstruct", static_cast<double>(v + 1) / static_cast<double>(m.views.size()));
  }
}

std::vector<Eigen::Isometry3d> turntable_priors(const std::string& dir, const TurntableAxis& axis) {
  if (!axis.known()) throw Error("", "turntable axis", "unknown: scanpipe calibrate-turntable writes one into the calibration file");
  std::vector<Eigen::Isometry3d> out;
  for (const auto& v : read_manifest(dir).views) out.push_back(turntable_world_from_view(axis, v.turntable_deg));
  return out;
}

void write_poses(const std::string& path, const MultiviewResult& r) {
  YAML::Emitter out;
  out << YAML::BeginMap << YAML::Key << "views" << YAML::Value << YAML::BeginSeq;
  for (std::size_t v = 0; v < r.poses.size(); ++v) {
    const Eigen::Matrix4d M = r.poses[v].world_from_view.matrix();
    std::vector<double> rows;
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) rows.push_back(M(i, j));
    out << YAML::BeginMap << YAML::Key << "id" << YAML::Value << v << YAML::Key << "world_from_view" << YAML::Value << YAML::Flow << rows;
    out << YAML::Key << "rotation_sigma_deg" << YAML::Value << r.poses[v].rotation_sigma_deg << YAML::Key << "translation_sigma" << YAML::Value
        << r.poses[v].translation_sigma << YAML::EndMap;
  }
  out << YAML::EndSeq << YAML::EndMap;
  const std::string text = std::string(out.c_str()) + "\n";
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, text.data(), text.size(), path); });
}

std::vector<Eigen::Isometry3d> read_poses(const std::string& path, std::size_t expected) {
  const YAML::Node root = load_yaml_file(path);
  const YAML::Node views = root["views"];
  if (!views || !views.IsSequence()) throw Error(path, "key views", "needs a list of {id, world_from_view}");
  if (views.size() != expected) throw Error(path, "key views", fmt::format("{} poses for {} views", views.size(), expected));
  std::vector<Eigen::Isometry3d> out;
  for (std::size_t v = 0; v < views.size(); ++v) {
    const std::string key = fmt::format("key views[{}].world_from_view", v);
    std::vector<double> m;
    try {
      m = views[v]["world_from_view"].as<std::vector<double>>();
    } catch (const YAML::Exception&) {
      throw Error(path, key, "needs 16 numbers (a 4x4 matrix, row-major)");
    }
    if (m.size() != 16) throw Error(path, key, fmt::format("{} numbers; a 4x4 matrix has 16", m.size()));
    Eigen::Matrix4d M;
    for (int i = 0; i < 16; ++i) M(i / 4, i % 4) = m[static_cast<std::size_t>(i)];
    const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
    if (!M.allFinite() || (R * R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-6 || R.determinant() < 0 ||
        M.row(3).transpose() != Eigen::Vector4d(0, 0, 0, 1))
      throw Error(path, key, "is not a rigid motion (a rotation, a translation, last row 0 0 0 1)");
    out.emplace_back(M);
  }
  return out;
}

nlohmann::json merge_seconds_report(const MergeSeconds& s) {
  return {{"transform", s.transform}, {"low_quality", s.low_quality}, {"simplify", s.simplify}, {"fuse", s.fuse}};
}

std::string registration_caveat(const MultiviewResult& r) {
  if (r.joint_converged || r.joint_refreshes == 0) return "";  // converged, or no joint refinement ran
  return fmt::format("; the joint registration stopped at {} refreshes before converging: poses may still be off along a direction the views hold weakly",
                     r.joint_refreshes);
}

nlohmann::json registration_report(const MultiviewResult& r) {
  nlohmann::json pairs = nlohmann::json::array(), poses = nlohmann::json::array();
  for (const auto& p : r.pairs)
    pairs.push_back({{"source", p.source}, {"target", p.target}, {"prior_overlap", p.prior_overlap}, {"accepted", p.accepted}, {"why", p.why},
                     {"overlap", p.overlap}, {"rms", p.rms}, {"final_rms", p.final_rms}, {"correction_deg", p.correction_deg},
                     {"correction", p.correction}, {"from_placement", p.from_placement}, {"icp_iterations", p.icp_iterations}});
  for (const auto& p : r.poses) poses.push_back({{"rotation_sigma_deg", p.rotation_sigma_deg}, {"translation_sigma", p.translation_sigma}});
  return {{"seconds", r.seconds}, {"pairwise_seconds", r.pairwise_seconds}, {"joint_seconds", r.joint_seconds},
          {"final_seconds", r.final_seconds},
          {"joint_refreshes", r.joint_refreshes}, {"joint_converged", r.joint_converged}, {"pairs", pairs}, {"poses", poses}};
}

}  // namespace scanpipe
