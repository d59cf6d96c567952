// Every input a fuzzer found a crash with (tests/fuzz/regressions/, named
// READER-what.ext) goes back through its reader: it must return or throw
// scanpipe::Error, nothing else. Under the sanitizer build (scripts/sanitize.sh) this
// also checks that the memory error or undefined behaviour found is gone.
#include <gtest/gtest.h>

#include <filesystem>

#include "core/config.hpp"
#include "core/io.hpp"
#include "core/recording.hpp"
#include "sim/rig.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;
namespace fs = std::filesystem;

TEST(FuzzRegressions, EveryFindingIsAnErrorOrAFile) {
  const fs::path dir = fs::path(SCANPIPE_TESTS_DIR) / "fuzz" / "regressions";
  std::size_t replayed = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    const std::string reader = name.substr(0, name.find('-'));
    const std::string bytes = read_text(e.path().string());
    SCOPED_TRACE(name);
    try {
      if (reader == "ply") parse_ply(bytes, name);
      else if (reader == "pcd") parse_pcd(bytes, name);
      else if (reader == "xyz") parse_xyz(bytes, name);
      else if (reader == "off") parse_off(bytes, name);
      else if (reader == "manifest") parse_manifest(bytes, name);
      else if (reader == "rig") sim::parse_rig(bytes, name);
      else if (reader == "config") parse_config_entries(bytes, name);
      else ADD_FAILURE() << "no reader is named " << reader;
    } catch (const Error&) {
    }
    ++replayed;
  }
  EXPECT_GE(replayed, 1u);
}
