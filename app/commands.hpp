#pragma once
// The subcommands of `scanpipe`. Each registers its options on the CLI11 app and sets the
// action run after parsing; actions return a JSON result that the command prints either
// as JSON (--json) or as a human summary.
#include <CLI/CLI.hpp>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/progress.hpp"
#include "pipeline/merge.hpp"

namespace scanpipe::app {

struct Context {
  bool json = false;
  bool quiet = false;
  int threads = 0;
  std::string config;
  Progress progress;
  // Set by the subcommand that was chosen; returns the result document.
  std::function<nlohmann::json()> action;
  // Checks that need the configuration file applied first (required-unless rules).
  std::function<void()> check;
};

void add_info(CLI::App& app, Context& ctx);
void add_convert(CLI::App& app, Context& ctx);
void add_sample(CLI::App& app, Context& ctx);
void add_normals(CLI::App& app, Context& ctx);
void add_simplify(CLI::App& app, Context& ctx);
void add_eval(CLI::App& app, Context& ctx);
void add_sim(CLI::App& app, Context& ctx);
void add_reconstruct(CLI::App& app, Context& ctx);
void add_calibrate(CLI::App& app, Context& ctx);
void add_calibrate_turntable(CLI::App& app, Context& ctx);
void add_sim_camera(CLI::App* sim, Context& ctx);
void add_cameras(CLI::App& app, Context& ctx);
void add_record(CLI::App& app, Context& ctx);
void add_merge(CLI::App& app, Context& ctx);
void add_scan(CLI::App& app, Context& ctx);
void add_replay(CLI::App& app, Context& ctx);
void add_render(CLI::App& app, Context& ctx);

// A JSON report written atomically (nothing when `path` is empty).
void write_report(const std::string& path, const nlohmann::json& report);

// OUT's companions: part.ply -> part.poses.yaml, part.report.json.
std::string beside(const std::string& out, const std::string& suffix);

// The final simplification's options (merge, scan, replay) and their exclusions.
void add_reduce_options(CLI::App* sub, MergeOptions& options);
void check_reduce_options(CLI::App* sub, const MergeOptions& options);

// Prints a result for a person (used when --json is not given).
void print_human(const nlohmann::json& result);

}  // namespace scanpipe::app
