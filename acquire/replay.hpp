#pragma once
// Frame sources that read back what was captured: a recording folder (manifest.json), or
// a plain folder of numbered images described by a small images.yaml (read_manifest reads
// both, core/recording.hpp). Each serves frames by view and pattern, as a camera would.
#include <string>

#include "core/acquisition.hpp"
#include "core/recording.hpp"

namespace scanpipe {

class ReplaySource final : public FrameSource {
 public:
  explicit ReplaySource(const std::string& recording);
  // `view` indexes the manifest's views (0 = the first listed).
  Frame capture(std::size_t view, std::size_t pattern, bool trigger) override;
  std::string name() const override { return "recording " + dir_; }
  int bit_depth() const override { return manifest_.bit_depth; }
  const Manifest& manifest() const { return manifest_; }

 private:
  std::string dir_;
  Manifest manifest_;
};

// The projector of a replay, for the sequencer: nothing to show, the frames are already
// there (replay runs as fast as reading allows), so no pattern images are rendered for it.
class NoProjector final : public PatternProjector {
 public:
  void load(const std::vector<std::vector<std::uint8_t>>&, int, int) override {}
  void show(std::size_t) override {}
  bool shows_images() const override { return false; }
  std::string name() const override { return "no projector (replay)"; }
};

}  // namespace scanpipe
