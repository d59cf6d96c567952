// scanpipe: structured-light scans to simplified point clouds.
// Exit codes: 0 success, 1 failure (bad input, I/O), 2 usage (bad command line or config).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>

#ifdef _OPENMP
#include <omp.h>
#endif

#include <fmt/format.h>

#include "app/commands.hpp"
#include "app/terminal.hpp"
#include "core/config.hpp"
#include "core/error.hpp"

namespace {

constexpr int kFailure = 1;
constexpr int kUsage = 2;

// Applies a YAML configuration: `key: value` for global options and `subcommand: {key:
// value}` for a subcommand's. The command line wins over the file. Every value goes
// through the same parsing and validation as on the command line; a problem names the
// file, line and key.
void apply_config(CLI::App& app, const std::string& path) {
  for (const auto& e : scanpipe::load_config_entries(path)) {
    const auto dot = e.key.find('.');
    CLI::App* scope = &app;
    std::string name = e.key;
    if (dot != std::string::npos) {
      const std::string sub = e.key.substr(0, dot);
      name = e.key.substr(dot + 1);
      try {
        scope = app.get_subcommand(sub);
      } catch (const CLI::OptionNotFound&) {
        throw scanpipe::Error(path, fmt::format("line {}", e.line), fmt::format("key {}: no subcommand '{}'", e.key, sub));
      }
      if (!scope->parsed()) continue;  // settings of another subcommand
    }
    CLI::Option* opt = nullptr;
    try {
      opt = scope->get_option("--" + name);
    } catch (const CLI::OptionNotFound&) {
    }
    if (!opt || name == "config" || opt->get_positional())
      throw scanpipe::Error(path, fmt::format("line {}", e.line), fmt::format("key {}: no such option", e.key));
    if (opt->count() > 0) continue;  // given on the command line
    try {
      if (opt->get_type_size() == 0) {  // a flag
        if (e.values.size() != 1 || (e.values[0] != "true" && e.values[0] != "false"))
          throw CLI::ConversionError(name, "expects true or false");
        if (e.values[0] == "true") opt->add_result(std::string("true"));
      } else {
        opt->add_result(e.values);
      }
      opt->run_callback();
    } catch (const CLI::Error& err) {
      throw scanpipe::Error(path, fmt::format("line {}", e.line), fmt::format("key {}: {}", e.key, err.what()));
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"scanpipe: structured-light scans to simplified point clouds (Shi, Liang & Liu 2011 k-means simplification)."};
  app.require_subcommand(1);
  app.set_version_flag("--version", "scanpipe 0.1.0");
  scanpipe::app::Context ctx;
  app.add_flag("--json", ctx.json, "Print the result as JSON on stdout and progress as JSON lines on stderr");
  app.add_flag("-q,--quiet", ctx.quiet, "No progress display");
  app.add_option("--threads", ctx.threads, "Worker threads for parallel loops (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--config", ctx.config, "YAML file of option values: 'key: value', or 'subcommand: {key: value}'")
      ->check(CLI::ExistingFile);
  app.footer("Exit codes: 0 success, 1 failure, 2 usage error. Run 'scanpipe SUBCOMMAND --help' for details.");

  scanpipe::app::add_info(app, ctx);
  scanpipe::app::add_convert(app, ctx);
  scanpipe::app::add_sample(app, ctx);
  scanpipe::app::add_normals(app, ctx);
  scanpipe::app::add_simplify(app, ctx);
  scanpipe::app::add_eval(app, ctx);
  scanpipe::app::add_sim(app, ctx);
  scanpipe::app::add_reconstruct(app, ctx);
  scanpipe::app::add_calibrate(app, ctx);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kUsage;
  }

  try {
    if (!ctx.config.empty()) apply_config(app, ctx.config);
    if (ctx.check) ctx.check();
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "scanpipe: usage error: %s\n", e.what());
    return kUsage;
  } catch (const scanpipe::Error& e) {
    std::fprintf(stderr, "scanpipe: usage error: %s\n", e.what());
    return kUsage;
  }
#ifdef _OPENMP
  if (ctx.threads > 0) omp_set_num_threads(ctx.threads);
#endif

  scanpipe::app::ProgressDisplay display(ctx.json, ctx.quiet);
  ctx.progress = display.callback();
  try {
    nlohmann::json result = ctx.action();
    display.finish();
    if (ctx.json)
      std::cout << result.dump(2) << std::endl;
    else
      scanpipe::app::print_human(result);
  } catch (const scanpipe::Error& e) {
    display.finish();
    std::fprintf(stderr, "scanpipe: error: %s\n", e.what());
    return kFailure;
  } catch (const std::exception& e) {
    display.finish();
    std::fprintf(stderr, "scanpipe: error: %s\n", e.what());
    return kFailure;
  }
  return 0;
}
