// scanpipe merge: registered views fused and reduced. Parsing and printing only; the work
// is pipeline/merge.hpp.
#include <filesystem>

#include <fmt/format.h>

#include "app/commands.hpp"
#include "app/options.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/outputs.hpp"
#include "pipeline/merge.hpp"

namespace scanpipe::app {
using nlohmann::json;

namespace {
json coarse_report(const CoarsePairReport& p) {
  return {{"source", p.source}, {"target", p.target}, {"accepted", p.accepted}, {"why", p.why}, {"matches", p.coarse.matches},
          {"inliers", p.coarse.inliers}, {"inlier_ratio", p.coarse.inlier_ratio}, {"feature_overlap", p.coarse.overlap},
          {"icp_overlap", p.icp_overlap}, {"icp_rms", p.icp_rms}};
}

}  // namespace

std::string beside(const std::string& out, const std::string& suffix) {
  const std::filesystem::path p(out);
  return (p.parent_path() / (p.stem().string() + suffix)).string();
}

void add_reduce_options(CLI::App* sub, MergeOptions& o) {
  sub->add_option("--ratio", o.ratio, "Kept share of the merged points: 0.1 or 10%")->capture_default_str()->transform(share());
  sub->add_option("--target", o.target, "Kept points (instead of --ratio)");
  sub->add_option("--interval", o.space_interval, "Space interval DT (instead of --ratio)")->check(positive_number());
  sub->add_option("--normal-tol", o.normal_tolerance, "Normal tolerance NT (radians)")->capture_default_str()->check(number_in(0, 3.14159));
  sub->add_flag_callback("--no-fuse", [&o] { o.fuse_kept = false; },
                "Keep the kept points as the views measured them, instead of projecting them onto the views' mean surface around them");
  sub->add_option("--min-quality", o.min_quality,
                  "Leave out merged points of decoder quality (fringe modulation over noise) below this where a better point lies within "
                  "about 4 view spacings; 0 keeps every point")
      ->capture_default_str()->check(non_negative_number());
  sub->add_option("--min-overlap", o.registration.min_overlap, "A pair needs this share of its samples paired")
      ->capture_default_str()->check(number_in(0, 1));
  sub->add_option("--pair-normal-agreement", o.registration.pair_normal_agreement_deg,
                  "For parts with sharp creases: in the joint registration, a sample whose nearest point in the other view has a normal more "
                  "than this many degrees from its own is paired with the nearest that agrees (20 helped the CAD parts measured); 0 takes the nearest")
      ->capture_default_str()->check(number_in(0, 90));
}

void check_reduce_options(CLI::App* sub, const MergeOptions& o) {
  const int chosen = (sub->get_option("--ratio")->count() > 0) + (o.target > 0) + (o.space_interval > 0);
  if (chosen > 1) throw CLI::ValidationError("--ratio", "--ratio, --target and --interval exclude each other");
}

void add_merge(CLI::App& app, Context& ctx) {
  struct Args {
    std::vector<std::string> views;
    std::string recording, poses, turntable, out;
    bool no_register = false;
    MergeOptions opt;
  };
  auto a = std::make_shared<Args>();
  auto* sub = app.add_subcommand("merge",
      "Register views (pairwise ICP checked per pair, then all poses refined jointly), fuse them keeping each point's view id, "
      "and simplify the merge with the k-means method. Writes OUT, OUT's .poses.yaml and .report.json beside it");
  sub->add_option("VIEWS", a->views, "View clouds in their camera frames (.ply, .pcd, .xyz)")->check(input_file());
  sub->add_option("--recording", a->recording, "A recording folder instead: its views decoded, its poses as the prior")->check(input_folder());
  sub->add_option("--poses", a->poses, "Prior world_from_view per view (poses.yaml, as merge writes it)")->check(input_file());
  sub->add_option("--turntable", a->turntable,
                  "A calibration file with the turntable's axis (scanpipe calibrate-turntable): the recording's priors from it and each view's angle")
      ->check(input_file());
  sub->add_flag("--no-register", a->no_register, "Trust the poses as given");
  sub->add_flag("--no-prior", a->opt.without_prior,
                "Ignore any poses: place the views by FPFH features and RANSAC, each with its next two in capture order, then register");
  sub->add_option("-o,--output", a->out, "The reduced merged cloud")->required();
  add_reduce_options(sub, a->opt);
  sub->callback([&ctx, a, sub] {
    ctx.check = [a, sub] {
      if (a->views.empty() == a->recording.empty()) throw CLI::ValidationError("VIEWS", "give view clouds or --recording, one of them");
      check_reduce_options(sub, a->opt);
      if (!a->turntable.empty() && a->recording.empty()) throw CLI::ValidationError("--turntable", "needs --recording (its views' angles)");
      if (!a->turntable.empty() && !a->poses.empty()) throw CLI::ValidationError("--turntable", "--turntable and --poses exclude each other");
      if (a->no_register && a->opt.without_prior) throw CLI::ValidationError("--no-prior", "--no-prior and --no-register exclude each other");
      if (a->no_register && a->poses.empty() && a->recording.empty())
        throw CLI::ValidationError("--no-register", "needs poses: --poses or a --recording's");
    };
    ctx.action = [&ctx, a] {
      std::vector<std::string> inputs = a->views;
      if (!a->recording.empty()) inputs.push_back(a->recording);
      if (!a->poses.empty()) inputs.push_back(a->poses);
      if (!a->turntable.empty()) inputs.push_back(a->turntable);
      OutputSet outs(inputs);
      const std::string out = outs.typed_file(a->out), poses_out = outs.file(beside(a->out, ".poses.yaml")),
                        report_out = outs.file(beside(a->out, ".report.json"));
      std::vector<PointCloud> views;
      std::vector<Eigen::Isometry3d> priors;
      if (!a->recording.empty()) {
        recording_views(a->recording, views, priors, ctx.progress);
      } else {
        for (const auto& v : a->views) views.push_back(read_cloud(v));
        priors.assign(views.size(), Eigen::Isometry3d::Identity());
      }
      if (!a->poses.empty()) priors = read_poses(a->poses, views.size());
      if (!a->turntable.empty()) {
        Manifest calib;
        read_calibration(a->turntable, calib);
        if (!calib.turntable.known()) throw Error(a->turntable, "turntable_axis_point", "missing: scanpipe calibrate-turntable writes the axis");
        priors = turntable_priors(a->recording, calib.turntable);
      }
      a->opt.register_views = !a->no_register;
      const MergeResult r = merge_views(std::move(views), priors, a->opt, ctx.progress);
      const json parameters{{"normal_tolerance", a->opt.normal_tolerance}, {"ratio", a->opt.ratio},      {"target", a->opt.target},
                            {"space_interval", r.space_interval},         {"register", a->opt.register_views},
                            {"no_prior", a->opt.without_prior},            {"min_overlap", a->opt.registration.min_overlap},
                            {"pair_normal_agreement_deg", a->opt.registration.pair_normal_agreement_deg},
                            {"fuse_kept", a->opt.fuse_kept},               {"min_quality", a->opt.min_quality}};
      WriteOptions header;
      header.comments = {fmt::format("scanpipe merge of {} views{}", r.registration.poses.size(), a->recording.empty() ? "" : " from " + a->recording),
                         "parameters " + parameters.dump()};
      write_cloud(out, r.reduced, header);
      write_poses(poses_out, r.registration);
      json j{{"output", a->out},        {"parameters", parameters},           {"views", r.registration.poses.size()},
             {"merged_points", r.merged.size()}, {"low_quality_left_out", r.left_out.size()}, {"kept", r.reduced.size()}, {"space_interval", r.space_interval},
             {"seconds", merge_seconds_report(r.seconds)}, {"registration", registration_report(r.registration)}};
      if (a->opt.without_prior) {
        json coarse = json::array();
        for (const auto& p : r.coarse.pairs) coarse.push_back(coarse_report(p));
        j["no_prior"] = {{"seconds", r.coarse.seconds}, {"pairs", coarse}};
      }
      write_report(report_out, j);
      outs.commit();
      std::size_t accepted = 0;
      for (const auto& p : r.registration.pairs) accepted += p.accepted;
      j["summary"] = fmt::format("{} views, {} of {} pairs accepted, {} points merged, {} kept (DT {:.4g}) into {}", r.registration.poses.size(), accepted,
                                 r.registration.pairs.size(), r.merged.size(), r.reduced.size(), r.space_interval, a->out) +
                     registration_caveat(r.registration);
      return j;
    };
  });
}

}  // namespace scanpipe::app
