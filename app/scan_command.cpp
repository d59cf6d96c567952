// scanpipe scan and replay: the scanner's jobs. Parsing and printing only; the work is
// pipeline/scan.hpp.
#include <fmt/format.h>

#include "app/commands.hpp"
#include "app/options.hpp"
#include "core/io.hpp"
#include "core/outputs.hpp"
#include "pipeline/report.hpp"
#include "pipeline/scan.hpp"

namespace scanpipe::app {
using nlohmann::json;

namespace {

struct JobArgs {
  std::string out;
  bool no_denoise = false;
  bool no_normal_refit = false;
  ScanOptions opt;
  // What the parsed options set that is not theirs directly.
  void finish() {
    opt.denoise = !no_denoise;
    opt.refit_registration_normals = !no_normal_refit;
  }
};

void add_job_options(CLI::App* sub, JobArgs& a) {
  sub->add_option("-o,--output", a.out, "The simplified merged cloud (.ply, .pcd, .xyz); its .report.json and .poses.yaml beside it")->required();
  add_reduce_options(sub, a.opt.merge);
  sub->add_flag("--no-denoise", a.no_denoise, "Keep each view as decoded (no bilateral filter along the normals)");
  sub->add_flag("--no-normal-refit", a.no_normal_refit,
                "Register each view with the normals it was denoised along, instead of normals estimated again on the denoised points");
  sub->add_option("--normal-window", a.opt.normals.grid_radius,
                  "Each view's normals: 0 (the pixel-grid triangles, the paper's choice), auto (a plane fit over a pixel window as "
                  "large as the view's noise needs) or a window radius in pixels")
      ->capture_default_str()
      ->transform(normal_window());
}

// A job's outputs, registered before the work starts (a missing folder is found before
// the scan, not after it): the staged names to write, the pictures' final names for the page.
struct JobFiles {
  std::string cloud, report, poses, html;
  ScanPictures final_names, staged;
};

JobFiles stage_job(const JobArgs& a, OutputSet& outs) {
  JobFiles f{outs.typed_file(a.out), outs.file(beside(a.out, ".report.json")), outs.file(beside(a.out, ".poses.yaml")),
             outs.file(beside(a.out, ".html")), {beside(a.out, ".png"), beside(a.out, "_views.png"), beside(a.out, "_error.png")}, {}};
  f.staged = {outs.file(f.final_names.part), outs.file(f.final_names.views), outs.file(f.final_names.error)};
  return f;
}

// Writes the cloud, its report and poses under their final names together.
// `what`: the job and its input ("scan of config/sim.yaml"), for the cloud's header.
json write_job(const ScanResult& r, JobArgs& a, const JobFiles& f, OutputSet& outs, const std::string& what) {
  json j = scan_report(r, a.opt);
  WriteOptions header;
  header.comments = {"scanpipe " + what, "parameters " + j["parameters"].dump()};
  write_cloud(f.cloud, r.merge.reduced, header);
  write_poses(f.poses, r.merge.registration);
  j["output"] = a.out;
  j["pictures"] = write_scan_pictures(r, f.staged);
  j["pictures"]["files"] = {f.final_names.part, f.final_names.views, f.final_names.error};
  j["html"] = beside(a.out, ".html");
  write_scan_html(f.html, j, f.final_names, j["pictures"]);
  write_report(f.report, j);
  outs.commit();
  std::size_t accepted = 0;
  for (const auto& p : r.merge.registration.pairs) accepted += p.accepted;
  std::string accuracy;
  if (r.accuracy)
    accuracy = fmt::format("; mean distance to the true part {:.4f} mm ({:.4f}% of its diagonal; best single view {:.4f} mm)", r.accuracy->mean,
                           100 * r.accuracy->mean / r.accuracy->diagonal, r.best_view_accuracy ? r.best_view_accuracy->mean : 0.0);
  j["summary"] = fmt::format(
      "{} views, {} frames in {:.2f} s; {} of {} pairs accepted; {} points merged, {} kept; {:.2f} s after the last frame -> {}{}", r.views.size(),
      r.frames, r.seconds, accepted, r.merge.registration.pairs.size(), r.merge.merged.size(), r.merge.reduced.size(), r.final_seconds, a.out, accuracy) +
                     registration_caveat(r.merge.registration);
  return j;
}

}  // namespace

void add_scan(CLI::App& app, Context& ctx) {
  struct Args : JobArgs {
    std::string rig = sim::default_rig_path(), record, format = "pgm", address = "127.0.0.1";
  };
  auto a = std::make_shared<Args>();
  a->opt.turntable_views = 8;
  auto* sub = app.add_subcommand("scan",
      "Scan a part: capture every view of the rig, decode and denoise each view while the next is captured, then register, merge and "
      "simplify with the k-means method (the simulator's fake GigE Vision camera by default)");
  sub->add_option("--rig", a->rig, "Rig file (YAML); its capture: section names the camera and projector")->capture_default_str()->check(input_file());
  add_job_options(sub, *a);
  sub->add_option("--turntable", a->opt.turntable_views, "A full turn of N stops (0: the rig's own angles)")->capture_default_str()->check(number_in(0, 360));
  sub->add_option("--record", a->record, "Also keep the raw frames as a recording in this folder (new or empty)");
  sub->add_option("--frame-format", a->format, "The recording's frame files: pgm or png")->capture_default_str()->check(CLI::IsMember({"pgm", "png"}));
  sub->add_option("--sim-address", a->address, "Where the simulator's camera is served (127.0.0.x)")->capture_default_str();
  sub->callback([&ctx, a, sub] {
    ctx.check = [a, sub] { check_reduce_options(sub, a->opt.merge); };
    ctx.action = [&ctx, a] {
      OutputSet outs({a->rig});
      const JobFiles files = stage_job(*a, outs);
      const sim::Rig rig = sim::load_rig(a->rig);
      a->finish();
      a->opt.record = a->record;
      a->opt.record_format = frame_format_from_name(a->format);
      a->opt.capture.sim_address = a->address;
      const ScanResult r = scan(rig, a->rig, a->opt, ctx.progress);
      json j = write_job(r, *a, files, outs, "scan of " + a->rig);
      j["rig"] = a->rig;
      return j;
    };
  });
}

void add_replay(CLI::App& app, Context& ctx) {
  struct Args : JobArgs {
    std::string dir;
  };
  auto a = std::make_shared<Args>();
  auto* sub = app.add_subcommand("replay", "The scan pipeline over a recording folder, as fast as the machine allows");
  sub->add_option("DIR", a->dir, "A recording (scanpipe record, scan --record, sim render) or an image folder")->required()->check(input_folder());
  add_job_options(sub, *a);
  sub->callback([&ctx, a, sub] {
    ctx.check = [a, sub] { check_reduce_options(sub, a->opt.merge); };
    ctx.action = [&ctx, a] {
      OutputSet outs({a->dir});
      const JobFiles files = stage_job(*a, outs);
      a->finish();
      const ScanResult r = replay(a->dir, a->opt, ctx.progress);
      json j = write_job(r, *a, files, outs, "replay of " + a->dir);
      j["recording"] = a->dir;
      return j;
    };
  });
}

}  // namespace scanpipe::app
