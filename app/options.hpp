#pragma once
// Option checks shared by every subcommand. CLI11's own number checks let NaN through
// (every comparison with NaN is false), so each of these parses the text itself and
// refuses NaN and infinities; messages print numbers briefly (%g), never 309 digits.
#include <CLI/CLI.hpp>
#include <string>

namespace scanpipe::app {

CLI::Validator finite_number();                      // any finite number
CLI::Validator positive_number();                    // finite and > 0
CLI::Validator non_negative_number();                // finite and >= 0
CLI::Validator number_in(double lo, double hi);      // finite and in [lo, hi]
// A share in (0, 1], written as a fraction (0.1) or a percentage (10%); a percentage is
// rewritten as the fraction.
CLI::Validator share();
// A grid window for organized scans' normals: auto (rewritten as -1, the radius chosen
// from the data) or a radius from 0 (the grid triangles) to 20 pixels.
CLI::Validator normal_window();
// An existing regular file / folder; says what is wrong otherwise (missing, a loop of
// symbolic links, a folder, a named pipe, unreadable) in words.
CLI::Validator input_file();
CLI::Validator input_folder();

}  // namespace scanpipe::app
