#pragma once
// The scanner's jobs: `scan` (capture every view of a rig and turn it into one simplified
// cloud while it is captured) and `replay` (the same over a recording, as fast as the
// machine allows). One pipeline serves both: the sequencer hands each frame on as it
// arrives; a decode thread folds it into the view's decoder and, at the view's last frame,
// decodes and triangulates; a view thread estimates normals and denoises the view while
// the next is captured, aligns its pairs with the views before it and refines the views
// so far together (IncrementalRegistration); after the last view the poses are refined
// jointly once more, and the views merged and simplified (pipeline/merge.hpp). A replay
// registers the same way, so it reproduces its scan's poses. Stages are joined by
// bounded queues, so memory holds a few frames and the finished views, however long the
// run. See docs/pipeline.md.
#include <optional>
#include <string>
#include <vector>

#include "acquire/recorder.hpp"
#include "core/normals.hpp"
#include "core/progress.hpp"
#include "pipeline/capture.hpp"
#include "pipeline/merge.hpp"
#include "reconstruct/reconstruct.hpp"
#include "simplify/metrics.hpp"

namespace scanpipe {

// A scan's merge: the registration without its final pass over more samples, which on the
// default rig's views cost about 1 s after the last frame for the same final cloud (its
// mean distance to the true part 0.0199 against 0.0197 mm; docs/pipeline.md), and with
// its pairs held to normals that agree within 20 degrees (pair_normal_agreement_deg; with
// the refitted normals below, the six scenes measured in docs/registration.md).
MergeOptions scan_merge_options();

struct ScanOptions {
  DecodeOptions decode;
  TriangulateOptions triangulate;
  NormalOptions normals;          // each view's, on its pixel grid (the triangles unless told)
  bool denoise = true;            // bilateral filter along the normals, widths from each view's spacing
  // After the denoise, the registration takes normals estimated again over the denoised
  // points; the merge keeps the ones the view was denoised along (the simplification and
  // the fusion were measured with those). docs/registration.md, "Normals refitted".
  bool refit_registration_normals = true;
  MergeOptions merge = scan_merge_options();  // registration, fusion and the final simplification
  std::size_t frame_queue = 64;   // frames waiting for the decoder (two views' worth of the default set)
  std::size_t view_queue = 2;     // views waiting for normals and denoising, and denoised ones for the registration (each)
  std::string record;             // also keep the raw frames as a recording here (scan only)
  FrameFormat record_format = FrameFormat::pgm;
  CaptureOptions capture;
  int turntable_views = 0;        // > 0: a full turn of this many stops replaces the rig's angles (scan only)
};
// Ctrl-C or SIGTERM ends the process through the command's signal watcher (core/outputs.hpp):
// nothing is left under a final name, and a recording keeps its complete views.

// Per view: what each stage made of it and how long it took.
struct ViewReport {
  std::size_t view = 0, frames = 0, points = 0;
  double capture_seconds = 0;   // first trigger to last frame
  double decode_seconds = 0;    // folding frames in and decoding (the decode thread's busy time)
  double triangulate_seconds = 0, normals_seconds = 0, denoise_seconds = 0;
  int normal_window = 0;        // the grid window's radius its normals took (0: the pixel-grid triangles)
  double ready_after_last_frame = 0;  // the view's last frame to its processed cloud
  std::array<std::size_t, kReasons> reasons{};  // pixels by why they have no point
};

struct ScanResult {
  MergeResult merge;
  std::vector<ViewReport> views;
  double seconds = 0;              // the whole job
  double capture_seconds = 0;      // first frame to last
  double final_seconds = 0;        // last frame to the simplified merge: the sum of
  double last_view_seconds = 0;    // ... the last view's processing (and its pairs' alignment),
  double register_seconds = 0, merge_simplify_seconds = 0;  // ... the rest of registration, merge and simplify
  std::size_t frames = 0, max_frames_queued = 0;
  nlohmann::json capture = nlohmann::json::object();  // the camera and its stream's counters (scan)
  std::optional<MeshDistance> accuracy, best_view_accuracy;  // against the true scene, when known
  std::optional<MeshDistance> unfused_accuracy;              // ... and the same kept points before their fusion
  std::string recording;           // the recording written (scan --record)
};

// Scans every view of the rig (its capture: section names the devices; the simulator's
// fake GigE Vision camera by default). Throws Error naming the device, view or pair that
// fails; with `record`, the views captured until then stay recorded.
ScanResult scan(const sim::Rig& rig, const std::string& rig_path, const ScanOptions& options, const Progress& progress = {});

// The same over a recording folder.
ScanResult replay(const std::string& recording, const ScanOptions& options, const Progress& progress = {});

// The run as a report: parameters, counts and timings per stage and view, registration
// pairs, the simplification's counts (the paper's Table 1) and accuracy when known.
nlohmann::json scan_report(const ScanResult& result, const ScanOptions& options);

}  // namespace scanpipe
