// libFuzzer targets, one per reader: the same source built once per target with
// SCANPIPE_FUZZ_TARGET naming the reader (tests/fuzz/CMakeLists.txt). A reader may only
// return or throw scanpipe::Error; anything else (a crash, a sanitizer report, another
// exception, an allocation over libFuzzer's -malloc_limit_mb) is a finding.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "core/config.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/recording.hpp"
#include "sim/rig.hpp"

#define SCANPIPE_PLY 1
#define SCANPIPE_PCD 2
#define SCANPIPE_XYZ 3
#define SCANPIPE_OFF 4
#define SCANPIPE_MANIFEST 5
#define SCANPIPE_RIG 6
#define SCANPIPE_CONFIG 7

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  try {
#if SCANPIPE_FUZZ_TARGET == SCANPIPE_PLY
    scanpipe::parse_ply(bytes, "fuzz.ply");
#elif SCANPIPE_FUZZ_TARGET == SCANPIPE_PCD
    scanpipe::parse_pcd(bytes, "fuzz.pcd");
#elif SCANPIPE_FUZZ_TARGET == SCANPIPE_XYZ
    // The first byte picks the layout, so one target covers .xyz, .xyzn and .xyzrgb.
    if (size == 0) return 0;
    const auto layout = static_cast<scanpipe::XyzLayout>(data[0] % 3);
    scanpipe::parse_xyz(bytes.substr(1), "fuzz.xyz", layout);
#elif SCANPIPE_FUZZ_TARGET == SCANPIPE_OFF
    scanpipe::parse_off(bytes, "fuzz.off");
#elif SCANPIPE_FUZZ_TARGET == SCANPIPE_MANIFEST
    scanpipe::parse_manifest(bytes, "manifest.json");
#elif SCANPIPE_FUZZ_TARGET == SCANPIPE_RIG
    scanpipe::sim::parse_rig(bytes, "rig.yaml");
#elif SCANPIPE_FUZZ_TARGET == SCANPIPE_CONFIG
    scanpipe::parse_config_entries(bytes, "config.yaml");
#else
#error "SCANPIPE_FUZZ_TARGET names no reader"
#endif
  } catch (const scanpipe::Error&) {
    // The expected answer to a bad file.
  }
  return 0;
}
