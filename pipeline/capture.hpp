#pragma once
// The rig as acquisition sees it, opened from a rig file: a frame source, a projector and
// a positioner, for the simulator (its fake GigE Vision camera reached through the real
// Aravis client path, its projector, its turntable) or for real devices (an Aravis
// camera, a window or DLPC350 projector, a person or a table turning the part). And the
// recording job on top of it: `scanpipe record`.
#include <functional>
#include <memory>
#include <string>

#include "acquire/aravis_camera.hpp"
#include "acquire/recorder.hpp"
#include "acquire/sequencer.hpp"
#include "core/progress.hpp"
#include "sim/rig.hpp"

namespace scanpipe {

struct OpenRig;  // what open_rig holds open (the simulator's server, a USB transport ...)

struct CaptureRig {
  std::shared_ptr<OpenRig> devices;
  FrameSource* source = nullptr;          // owned by `devices`
  PatternProjector* projector = nullptr;  // owned by `devices`
  Positioner position;                    // brings a view before the camera
  AcceptedSettings camera;                // what the camera accepted
  Manifest manifest;                      // calibration and pattern set; poses when known
};

struct CaptureOptions {
  std::string sim_address = "127.0.0.1";  // where the simulator's camera is served
  std::string sim_serial = "SCANPIPE-SIM";
  // For a real rig without a turntable controller: called before each view (the command
  // asks a person to turn the part). Unused for the simulator.
  Positioner manual_position;
};

// Opens the devices the rig file's capture: section names. Throws Error naming the
// device and the problem (no camera, a feature the camera lacks, no display, no USB).
CaptureRig open_rig(const sim::Rig& rig, const std::string& rig_path, const CaptureOptions& options = {});

struct RecordOptions {
  FrameFormat format = FrameFormat::pgm;  // keeps up with 30 fps where PNG does not (docs/acquisition.md)
  std::vector<std::size_t> views;  // empty: every view of the rig
  CaptureOptions capture;
};

struct RecordResult {
  Manifest manifest;
  std::vector<ViewCapture> views;
  double seconds = 0, write_seconds = 0;
  std::size_t frames = 0, bytes = 0;
};

// A recorder for `dir` with the rig's calibration and pattern set; for the simulator also
// its scene (scene.ply), so that a replay can score against the truth.
std::unique_ptr<Recorder> open_recorder(const CaptureRig& r, const sim::Rig& rig, const std::string& dir, FrameFormat format);

// Captures every view into a recording folder, view by view (docs/acquisition.md).
RecordResult record(const sim::Rig& rig, const std::string& rig_path, const std::string& dir, const RecordOptions& options,
                    const Progress& progress = {});

// The capture section of a report: the camera as it accepted the settings, and the
// stream's counters.
nlohmann::json capture_report(const AcceptedSettings& camera, const StreamStats& stats);

}  // namespace scanpipe
