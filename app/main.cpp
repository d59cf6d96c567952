// scanpipe: structured-light scans to simplified point clouds.
// Exit codes: 0 success, 1 failure (bad input, I/O), 2 usage (bad command line or config),
// 128 + N when stopped by signal N (130 for Ctrl-C, 143 for SIGTERM). With --json every
// error is also a JSON object on stdout.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>

#ifdef _OPENMP
#include <omp.h>
#endif

#include <fmt/format.h>

#include "app/commands.hpp"
#include "app/options.hpp"
#include "app/terminal.hpp"
#include "core/config.hpp"
#include "core/error.hpp"
#include "core/memory.hpp"
#include "core/outputs.hpp"

namespace {

constexpr int kFailure = 1;
constexpr int kUsage = 2;

// The error for a person on stderr and, with --json, for a program on stdout.
int fail(int code, bool json, const std::string& message, const scanpipe::Error* e = nullptr) {
  std::fprintf(stderr, "scanpipe: %s%s\n", code == kUsage ? "usage error: " : "error: ", message.c_str());
  if (json) {
    nlohmann::json j{{"error", {{"message", message}, {"exit_code", code}, {"kind", code == kUsage ? "usage" : "failure"}}}};
    if (e) {
      if (!e->file().empty()) j["error"]["file"] = e->file();
      if (!e->where().empty()) j["error"]["where"] = e->where();
      j["error"]["problem"] = e->problem();
    }
    std::cout << j.dump(2) << std::endl;
  }
  return code;
}

bool asks_for_json(int argc, char** argv) {
  for (int i = 1; i < argc; ++i)
    if (std::string(argv[i]) == "--json") return true;
  return false;
}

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
    }
    CLI::Option* opt = nullptr;
    try {
      opt = scope->get_option("--" + name);
    } catch (const CLI::OptionNotFound&) {
    }
    // Checked for every subcommand's keys, so a misspelt key never goes unnoticed.
    if (!opt || name == "config" || opt->get_positional())
      throw scanpipe::Error(path, fmt::format("line {}", e.line), fmt::format("key {}: no such option", e.key));
    if (scope != &app && !scope->parsed()) continue;  // settings of another subcommand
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
  // Before any thread exists, so every thread inherits the blocked signals.
  scanpipe::install_interrupt_cleanup();
  scanpipe::keep_freed_memory();
  using namespace scanpipe::app;
  CLI::App app{"scanpipe: structured-light scans to simplified point clouds (Shi, Liang & Liu 2011 k-means simplification)."};
  app.require_subcommand(1);
  app.set_version_flag("--version", "scanpipe 0.1.0");
  scanpipe::app::Context ctx;
  app.add_flag("--json", ctx.json, "Print the result as JSON on stdout and progress as JSON lines on stderr");
  app.add_flag("-q,--quiet", ctx.quiet, "No progress display");
  app.add_option("--threads", ctx.threads, "Worker threads for parallel loops (default: all cores)")
      ->check(non_negative_number());
  app.add_option("--config", ctx.config, "YAML file of option values: 'key: value', or 'subcommand: {key: value}'")
      ->check(input_file());
  app.footer("Global options may also follow the subcommand. Exit codes: 0 success, 1 failure (input or I/O), 2 usage error, "
             "130/143 interrupted (SIGINT/SIGTERM; nothing is left under a final name). "
             "Run 'scanpipe SUBCOMMAND --help' for details.");
  // Global options after the subcommand too: subcommands pass what they do not know up.
  app.fallthrough();

  scanpipe::app::add_info(app, ctx);
  scanpipe::app::add_convert(app, ctx);
  scanpipe::app::add_sample(app, ctx);
  scanpipe::app::add_normals(app, ctx);
  scanpipe::app::add_simplify(app, ctx);
  scanpipe::app::add_eval(app, ctx);
  scanpipe::app::add_sim(app, ctx);
  scanpipe::app::add_reconstruct(app, ctx);
  scanpipe::app::add_calibrate(app, ctx);
  scanpipe::app::add_calibrate_turntable(app, ctx);
  scanpipe::app::add_cameras(app, ctx);
  scanpipe::app::add_record(app, ctx);
  scanpipe::app::add_merge(app, ctx);
  scanpipe::app::add_scan(app, ctx);
  scanpipe::app::add_replay(app, ctx);
  scanpipe::app::add_render(app, ctx);

  const bool json_wanted = asks_for_json(argc, argv);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    return fail(kUsage, json_wanted, std::string(e.what()) + " (see --help)");
  }

  try {
    if (!ctx.config.empty()) apply_config(app, ctx.config);
    if (ctx.check) ctx.check();
  } catch (const CLI::ParseError& e) {
    return fail(kUsage, ctx.json, e.what());
  } catch (const scanpipe::Error& e) {
    return fail(kUsage, ctx.json, e.what(), &e);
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
    // Outputs are written under staged names: say the name the user gave.
    const scanpipe::Error named(scanpipe::final_name_of(e.file()), e.where(), e.problem());
    return fail(kFailure, ctx.json, named.what(), &named);
  } catch (const CLI::ParseError& e) {  // a rule only the action can check
    display.finish();
    return fail(kUsage, ctx.json, e.what());
  } catch (const std::bad_alloc&) {
    display.finish();
    return fail(kFailure, ctx.json, "out of memory: the input needs more memory than this machine can give");
  } catch (const std::exception& e) {
    // Not ours: a library's words. Said as such, so they are never mistaken for a diagnosis.
    display.finish();
    return fail(kFailure, ctx.json, fmt::format("internal error (please report): {}", e.what()));
  }
  return 0;
}
