#pragma once
// GigE Vision and USB3 Vision cameras through Aravis: listing, opening by id, serial or
// address, configuration with read-back, and triggered capture that survives the faults
// GigE Vision streams have (docs/acquisition.md, docs/aravis.md).
#include <memory>
#include <string>
#include <vector>

#include "core/acquisition.hpp"

namespace scanpipe {

struct CameraInfo {
  std::string id, vendor, model, serial, address, protocol;  // protocol: GigEVision, USB3Vision, ...
};

// Every camera Aravis finds on every interface (discovery takes about a second).
std::vector<CameraInfo> list_cameras();

// One requested setting and what the camera made of it.
struct SettingReport {
  std::string feature;    // the GenICam feature (ExposureTime, Width, ...)
  std::string requested, accepted;
  bool adjusted = false;  // the camera clamped or rounded it
};

// What the camera runs with after configuration, read back from it.
struct AcceptedSettings {
  CameraInfo camera;
  Region region;
  int binning = 1;
  std::string pixel_format;
  int bit_depth = 8;
  double exposure_us = 0, gain = 0, frame_rate = 0;  // 0 when the camera lacks the feature
  std::string trigger;
  int packet_size = 0, packet_delay = 0;             // GigE Vision only
  int buffers = 0;
  double frame_retention_ms = 0, timeout_ms = 0;
  int retries = 0;
  std::vector<SettingReport> settings;               // every setting the rig file gave
};

class AravisCamera final : public FrameSource {
 public:
  // Opens settings.device (an IP address is reached without discovery) and applies the
  // settings. Throws Error naming the camera and the feature: a feature the camera lacks,
  // a pixel format it does not offer, a serial other than `expected_serial` (when given).
  explicit AravisCamera(const CameraSettings& settings, const std::string& expected_serial = "");
  ~AravisCamera() override;
  AravisCamera(const AravisCamera&) = delete;
  AravisCamera& operator=(const AravisCamera&) = delete;

  // One frame per call. A frame that times out or arrives damaged is triggered again up
  // to `retries` times; frames that were exposed before the trigger are discarded (they
  // belong to an earlier pattern). A camera that stops answering is reported within about
  // a second, by a GVCP probe of its own, not after Aravis's timeouts.
  Frame capture(std::size_t view, std::size_t pattern, bool trigger) override;
  StreamStats stats() const override;
  std::string name() const override;
  int bit_depth() const override { return accepted_.bit_depth; }
  const AcceptedSettings& accepted() const { return accepted_; }

  struct Handles;

 private:
  void configure(const CameraSettings& s);
  void open_stream(const CameraSettings& s);
  bool wait_frame(Frame& out, std::int64_t trigger_ns, std::size_t view, std::size_t pattern);
  void check_alive(std::size_t view, std::size_t pattern);
  std::string stream_counters() const;

  std::unique_ptr<Handles> h_;
  AcceptedSettings accepted_;
  StreamStats ours_;
  double opened_ = 0;
};

}  // namespace scanpipe
