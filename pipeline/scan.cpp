#include "pipeline/scan.hpp"

#include <chrono>
#include <exception>
#include <filesystem>
#include <mutex>
#include <thread>

#include <fmt/format.h>

#include "acquire/replay.hpp"
#include "core/bounded_queue.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/normals.hpp"
#include "core/stopwatch.hpp"
#include "simplify/denoise.hpp"
#include "sim/render.hpp"

namespace scanpipe {

MergeOptions scan_merge_options() {
  MergeOptions o;
  o.registration.final_samples = 0;
  o.registration.pair_normal_agreement_deg = 20;
  // The scan registers its views denoised (simplify/denoise.hpp) with their normals refitted:
  // already smoothed, and its registration was measured so, not on window planes as well.
  o.registration.window_plane_turn_deg = 0;
  return o;
}

namespace {

using Clock = SteadyClock;

// A denoised view's normals estimated again on its pixel grid. The denoise moved each point
// along the normal first estimated, over one to two spacings: the surface it leaves is
// smoother than the decoded one, and so are normals fitted to it, which is what holds the
// registration's pairs to their own face (docs/registration.md, "Normals refitted").
std::vector<Eigen::Vector3d> normals_of_denoised(const PointCloud& denoised, const NormalOptions& options) {
  PointCloud grid;
  grid.positions = denoised.positions;
  grid.pixels = denoised.pixels;
  grid.width = denoised.width;
  grid.height = denoised.height;
  estimate_normals(grid, options);
  return std::move(grid.normals);
}

struct DecodedItem {
  PointCloud cloud;
  ViewReport report;
  Clock::time_point last_frame;
};

// A view with its normals, denoised: what the merge keeps of it (positions, normals,
// quality), for the registration.
struct PreparedItem {
  PointCloud view;
  ViewReport report;
  std::vector<Eigen::Vector3d> registration_normals;  // empty: the view's own
};

// The per-view stages behind the capture: a decode thread, a view thread (normals,
// denoising) and a registration thread, joined by bounded queues. add() is the
// sequencer's sink; finish() waits for the last view.
class ViewPipeline {
 public:
  // Each view's pairs are aligned as it is ready, and the views so far refined together
  // before the next, in a replay as in a scan: a replay then reproduces its scan's poses.
  // On three recordings it was more accurate than registering at the end, faster on two
  // and slower on one (docs/pipeline.md, "The fusion's grid, the low-quality step in
  // place, and the allocator").
  ViewPipeline(const Manifest& m, int bit_depth, const ScanOptions& o, const std::vector<Eigen::Isometry3d>& priors, const Progress& progress)
      : o_(o),
        decoder_(m.patterns, m.camera.width, m.camera.height, bit_depth, o.decode),
        rays_(ray_table(m)),
        per_view_(pattern_frames(m.patterns).size()),
        views_(priors.size()),
        expected_(priors.size() * per_view_),
        priors_(priors),
        progress_(progress),
        frames_(o.frame_queue),
        decoded_(o.view_queue),
        prepared_(o.view_queue) {
    decode_thread_ = std::thread([this] { guarded([this] { decode_loop(); }); });
    view_thread_ = std::thread([this] { guarded([this] { view_loop(); }); });
    register_thread_ = std::thread([this] { guarded([this] { register_loop(); }); });
  }
  ~ViewPipeline() { stop(); }
  ViewPipeline(const ViewPipeline&) = delete;
  ViewPipeline& operator=(const ViewPipeline&) = delete;

  void add(Frame&& f) {
    if (!frames_.push(std::move(f))) rethrow();  // a stage failed: end the capture with its error
    max_queued_ = std::max(max_queued_, frames_.size());
    // The step names the view being captured: a terminal shows it, --json prints a line
    // when each view starts; the fraction counts frames over the whole run.
    ++added_;
    report(progress_, fmt::format("capture view {}/{}", (added_ - 1) / per_view_ + 1, views_), static_cast<double>(added_) / static_cast<double>(expected_));
  }
  // Waits for every queued view; rethrows a stage's error.
  void finish() {
    stop();
    rethrow();
  }
  std::vector<PointCloud> views;
  std::vector<ViewReport> reports;
  // The views registered as they came (a prior to refine from and more than one view),
  // their pairs aligned while the next was captured; finish() has not run.
  std::unique_ptr<IncrementalRegistration> registration;
  std::size_t max_queued() const { return max_queued_; }
  std::size_t frames() const { return added_; }

 private:
  template <typename F>
  void guarded(F&& f) {
    try {
      f();
    } catch (...) {
      std::lock_guard lock(m_);
      if (!error_) error_ = std::current_exception();
      frames_.close();
      decoded_.close();
      prepared_.close();
    }
  }
  void rethrow() {
    std::lock_guard lock(m_);
    if (error_) std::rethrow_exception(error_);
  }
  void stop() {
    frames_.close();
    if (decode_thread_.joinable()) decode_thread_.join();
    if (view_thread_.joinable()) view_thread_.join();
    if (register_thread_.joinable()) register_thread_.join();
  }

  // Folds each frame in as it arrives; at a view's last frame, decodes and triangulates.
  void decode_loop() {
    DecodedItem item;
    DecodedView d;
    auto busy = Clock::duration::zero();
    while (auto f = frames_.pop()) {
      const auto t0 = Clock::now();
      if (decoder_.frames_added() == 0) {
        item.report = {};
        item.report.view = f->view;
        first_host_time_ = f->host_time;
      }
      decoder_.add(f->pixels.data());
      item.report.frames = decoder_.frames_added();
      busy += Clock::now() - t0;
      if (!decoder_.complete()) continue;
      item.last_frame = t0;
      item.report.capture_seconds = f->host_time - first_host_time_;
      decoder_.finish(d);
      decoder_.restart();
      item.report.decode_seconds = std::chrono::duration<double>(busy + (Clock::now() - t0)).count();
      busy = Clock::duration::zero();
      item.report.reasons = d.reason_counts();
      const auto t1 = Clock::now();
      triangulate(d, rays_, item.cloud, o_.triangulate);
      item.report.triangulate_seconds = seconds_since(t1);
      if (!decoded_.push(std::move(item))) return;
      item = {};
    }
    decoded_.close();
  }

  // Normals from the pixel grid (toward the camera) and denoising, while the next view
  // is captured and decoded.
  void view_loop() {
    while (auto item = decoded_.pop()) {
      PointCloud& c = item->cloud;
      ViewReport& r = item->report;
      r.points = c.size();
      if (c.size() < 100)
        throw Error("", fmt::format("view {}", r.view), fmt::format("{} points decoded: the part is not in view, or not lit", c.size()));
      auto t = Clock::now();
      NormalOptions no = o_.normals;
      no.viewpoint = Eigen::Vector3d::Zero();  // a view's points are in its camera's frame
      r.normal_window = estimate_normals(c, no);
      r.normals_seconds = seconds_since(t);
      PreparedItem prepared;
      if (o_.denoise) {
        t = Clock::now();
        bilateral_filter(c, default_bilateral(c));
        r.denoise_seconds = seconds_since(t);
        if (o_.refit_registration_normals && registers_as_views_come()) {
          t = Clock::now();
          prepared.registration_normals = normals_of_denoised(c, no);
          r.normals_seconds += seconds_since(t);
        }
      }
      r.ready_after_last_frame = seconds_since(item->last_frame);
      // A merge keeps positions, normals and quality; the rest of a view is not needed.
      prepared.report = r;
      prepared.view.positions = std::move(c.positions);
      prepared.view.normals = std::move(c.normals);
      prepared.view.quality = std::move(c.quality);
      if (!prepared_.push(std::move(prepared))) return;
    }
    prepared_.close();
  }

  // Each view into the registration on a thread of its own: a replay's views come faster
  // than they are registered, and the view thread's next normals and denoising fill the
  // core the registration's serial steps (its k-d trees) leave idle (docs/pipeline.md).
  void register_loop() {
    while (auto item = prepared_.pop()) {
      // The registration's normals in place of the view's while it is added (it keeps a copy).
      const bool refitted = !item->registration_normals.empty();
      if (refitted) std::swap(item->view.normals, item->registration_normals);
      register_view(item->view, item->report.view);
      if (refitted) std::swap(item->view.normals, item->registration_normals);
      views.push_back(std::move(item->view));
      reports.push_back(std::move(item->report));
      report(progress_, fmt::format("view {}/{} ready", views.size(), views_), static_cast<double>(views.size()) / static_cast<double>(views_));
    }
  }

  // Whether views are registered as they come (else the merge places them afterwards).
  bool registers_as_views_come() const {
    const MergeOptions& m = o_.merge;
    return m.register_views && !m.without_prior && views_ >= 2;
  }

  // The view into the registration, its frame set by the first view.
  void register_view(const PointCloud& view, std::size_t v) {
    const MergeOptions& m = o_.merge;
    if (!registers_as_views_come()) return;
    if (!registration) registration = std::make_unique<IncrementalRegistration>(m.registration, registration_frame(view, priors_[v]));
    registration->add(view, priors_[v]);
    // Until the next view is ready, the views so far refined together; after the last,
    // finish() does it.
    if (v + 1 < views_) registration->refine_so_far();
  }

  const ScanOptions& o_;
  Decoder decoder_;
  RayTable rays_;
  std::size_t per_view_, views_, expected_;
  std::vector<Eigen::Isometry3d> priors_;
  Progress progress_;
  BoundedQueue<Frame> frames_;
  BoundedQueue<DecodedItem> decoded_;
  BoundedQueue<PreparedItem> prepared_;
  std::thread decode_thread_, view_thread_, register_thread_;
  std::mutex m_;
  std::exception_ptr error_;
  std::size_t added_ = 0, max_queued_ = 0;
  double first_host_time_ = 0;
};

// After the last view: register, merge, simplify; the accuracy against the truth.
void conclude(ScanResult& r, ViewPipeline& p, const std::vector<Eigen::Isometry3d>& priors, const ScanOptions& o, const Mesh* truth,
              Clock::time_point last_frame, const Progress& progress) {
  p.finish();
  r.last_view_seconds = seconds_since(last_frame);
  r.views = p.reports;
  r.frames = p.frames();
  r.max_frames_queued = p.max_queued();
  if (p.registration) r.merge = merge_registered(p.views, p.registration->finish(progress), o.merge, progress);
  else r.merge = merge_views(std::move(p.views), priors, o.merge, progress);
  // After the last frame only: the pairs aligned as the views came are not counted.
  r.register_seconds = r.merge.registration.seconds - r.merge.registration.incremental_seconds + r.merge.coarse.seconds;
  r.final_seconds = seconds_since(last_frame);
  r.merge_simplify_seconds = r.final_seconds - r.last_view_seconds - r.register_seconds;
  if (!truth) return;
  // Scored off the clock: the merge, and each view on its own placed by its prior (the
  // simulator's true pose), taken back out of the merge by its view id.
  const MeshIndex mesh(*truth);  // one triangle tree for the ten clouds scored
  r.accuracy = distance_to_mesh(r.merge.reduced, mesh);
  if (o.merge.fuse_kept) r.unfused_accuracy = distance_to_mesh(select(r.merge.merged, r.merge.kept), mesh);
  // Each view whole, as it was decoded: its points left out of the merge for low quality too.
  std::vector<PointCloud> placed(priors.size());
  std::vector<Eigen::Isometry3d> prior_from_world;
  for (std::size_t v = 0; v < priors.size(); ++v)
    prior_from_world.push_back(priors[v] * r.merge.registration.poses[v].world_from_view.inverse());
  for (const PointCloud* part : {&r.merge.merged, &r.merge.left_out})
    for (std::size_t i = 0; i < part->size(); ++i) {
      const auto v = static_cast<std::size_t>(part->view_ids[i]);
      placed[v].positions.push_back(prior_from_world[v] * part->positions[i]);
    }
  for (const PointCloud& view : placed) {
    const MeshDistance d = distance_to_mesh(view, mesh);
    if (!r.best_view_accuracy || d.mean < r.best_view_accuracy->mean) r.best_view_accuracy = d;
  }
}

// Runs the sequencer into the pipeline; returns when the last frame has been handed on.
Clock::time_point run_capture(FrameSource& source, PatternProjector& projector, const PatternSet& patterns, const std::vector<std::size_t>& order,
                              const Positioner& position, ViewPipeline& p, Recorder* rec, const std::function<void(const ViewCapture&)>& view_done) {
  capture_views(
      source, projector, patterns, order, position,
      [&](Frame&& f) {
        if (rec) {
          Frame copy = f;
          rec->add(std::move(copy));
        }
        p.add(std::move(f));
      },
      view_done);
  return Clock::now();
}

}  // namespace

ScanResult scan(const sim::Rig& rig_in, const std::string& rig_path, const ScanOptions& o, const Progress& progress) {
  const auto t0 = Clock::now();
  sim::Rig rig = rig_in;
  if (o.turntable_views > 0) sim::set_turntable_run(rig, o.turntable_views);
  CaptureRig r = open_rig(rig, rig_path, o.capture);
  const bool simulated = r.manifest.source == "simulator";
  const int bit_depth = simulated ? rig.camera.bit_depth : r.camera.bit_depth;
  const std::size_t n = sim::view_count(rig);
  std::vector<std::size_t> order(n);
  std::vector<Eigen::Isometry3d> priors;
  for (std::size_t v = 0; v < n; ++v) {
    order[v] = v;
    // The rig's turntable (the simulator's is the truth: its axis is the calibrated one);
    // a real rig without one leaves registration to find the poses from identity.
    priors.push_back(simulated ? sim::view_pose(rig, v).inverse() : Eigen::Isometry3d::Identity());
  }
  std::unique_ptr<Recorder> rec;
  if (!o.record.empty()) rec = open_recorder(r, rig, o.record, o.record_format);
  ScanResult out;
  ViewPipeline p(r.manifest, bit_depth, o, priors, progress);
  const Clock::time_point last = run_capture(*r.source, *r.projector, rig.patterns, order, r.position, p, rec.get(), [&](const ViewCapture& c) {
    if (rec) rec->view_done(c.view, static_cast<int>(c.view), rig.free_views.camera_from_mesh.empty() ? rig.turntable.angles_deg[c.view] : 0.0,
                            simulated ? sim::view_pose(rig, c.view).matrix() : Eigen::Matrix4d::Identity());
  });
  out.capture_seconds = seconds_since(t0);
  out.capture = capture_report(r.camera, r.source->stats());
  if (rec) {
    rec->finish(out.capture);
    out.recording = o.record;
  }
  // The devices closed as soon as the last frame is in, beside the last view's processing:
  // the simulator's camera thread polls its sockets until it is closed, about a tenth of a
  // core through the merge (docs/pipeline.md).
  r.devices.reset();
  const std::optional<Mesh> truth = simulated ? std::optional<Mesh>(sim::load_scene(rig)) : std::nullopt;
  conclude(out, p, priors, o, truth ? &*truth : nullptr, last, progress);
  out.seconds = seconds_since(t0);
  return out;
}

ScanResult replay(const std::string& dir, const ScanOptions& o, const Progress& progress) {
  const auto t0 = Clock::now();
  ReplaySource source(dir);
  NoProjector projector;
  const Manifest& m = source.manifest();
  std::vector<std::size_t> order(m.views.size());
  std::vector<Eigen::Isometry3d> priors;
  for (std::size_t v = 0; v < m.views.size(); ++v) {
    order[v] = v;
    priors.emplace_back(Eigen::Isometry3d(m.views[v].pose).inverse());  // the manifest's pose maps the scene into the camera
  }
  ScanResult out;
  ViewPipeline p(m, m.bit_depth, o, priors, progress);
  const Clock::time_point last = run_capture(source, projector, m.patterns, order, [](std::size_t) {}, p, nullptr, {});
  out.capture_seconds = seconds_since(t0);
  std::optional<Mesh> truth;
  if (!m.scene.empty()) truth = read_mesh((std::filesystem::path(dir) / m.scene).string());
  conclude(out, p, priors, o, truth ? &*truth : nullptr, last, progress);
  out.seconds = seconds_since(t0);
  return out;
}

namespace {
nlohmann::json distance_json(const MeshDistance& d) {
  return {{"mean", d.mean}, {"rms", d.rms}, {"max", d.max}, {"mean_of_diagonal", d.diagonal > 0 ? d.mean / d.diagonal : 0}, {"points", d.points}};
}
}  // namespace

nlohmann::json scan_report(const ScanResult& r, const ScanOptions& o) {
  using nlohmann::json;
  json views = json::array();
  for (const auto& v : r.views) {
    json reasons = json::object();
    for (std::size_t k = 0; k < kReasons; ++k) reasons[reason_name(static_cast<Invalid>(k))] = v.reasons[k];
    views.push_back({{"view", v.view}, {"frames", v.frames}, {"points", v.points}, {"capture_seconds", v.capture_seconds},
                     {"decode_seconds", v.decode_seconds}, {"triangulate_seconds", v.triangulate_seconds}, {"normals_seconds", v.normals_seconds},
                     {"normal_window", v.normal_window}, {"denoise_seconds", v.denoise_seconds}, {"ready_after_last_frame", v.ready_after_last_frame}, {"pixels", reasons}});
  }
  const SimplifyStats& s = r.merge.simplify;
  json j{{"parameters",
          {{"normal_window", o.normals.grid_radius < 0 ? json("auto") : json(o.normals.grid_radius)}, {"denoise", o.denoise}, {"normal_tolerance", o.merge.normal_tolerance}, {"ratio", o.merge.ratio}, {"target", o.merge.target},
           {"space_interval", r.merge.space_interval}, {"fuse_kept", o.merge.fuse_kept}, {"min_quality", o.merge.min_quality},
           {"pair_normal_agreement_deg", o.merge.registration.pair_normal_agreement_deg},
           {"refit_registration_normals", o.refit_registration_normals && o.denoise}, {"frame_queue", o.frame_queue}, {"view_queue", o.view_queue}}},
         {"views", views},
         {"frames", r.frames},
         {"max_frames_queued", r.max_frames_queued},
         {"seconds", {{"total", r.seconds}, {"capture", r.capture_seconds}, {"after_last_frame", r.final_seconds},
                      {"last_view", r.last_view_seconds}, {"register", r.register_seconds}, {"merge_and_simplify", r.merge_simplify_seconds}, {"merge", merge_seconds_report(r.merge.seconds)}}},
         {"registration", registration_report(r.merge.registration)},
         {"merged_points", r.merge.merged.size()},
         {"low_quality_left_out", r.merge.left_out.size()},
         {"kept", r.merge.reduced.size()},
         // The paper's Table 1 for the final simplification.
         {"simplification", {{"input_points", s.input_points}, {"initial_centroids", s.initial_centroids}, {"boundary_clusters", s.boundary_clusters},
                             {"boundary_splits", s.boundary_splits}, {"clusters", s.clusters}, {"leaves", s.leaves},
                             {"refined_clusters", s.refined_clusters}, {"kept", s.kept}, {"max_depth", s.max_depth}}}};
  if (!r.capture.empty()) j["capture"] = r.capture;
  if (!r.recording.empty()) j["recording"] = r.recording;
  if (r.accuracy) j["accuracy"] = distance_json(*r.accuracy);
  if (r.best_view_accuracy) j["best_single_view_accuracy"] = distance_json(*r.best_view_accuracy);
  if (r.unfused_accuracy) j["unfused_accuracy"] = distance_json(*r.unfused_accuracy);
  return j;
}

}  // namespace scanpipe
