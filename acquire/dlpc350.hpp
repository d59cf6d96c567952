#pragma once
// TI's DLPC350 controller (LightCrafter 4500 class) over USB HID, as far as a
// structured-light rig needs it: pattern-sequence mode, the pattern sequence (its lookup
// table) and exposure, the trigger output to the camera, start, stop, validation, status
// and error codes. The protocol is in docs/acquisition.md; the transport is an interface
// so that tests check every byte against transcripts and the rig uses libusb.
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/acquisition.hpp"

namespace scanpipe {

// One HID report each way: 64 bytes out (after the report id, which is 0), up to 64 in.
class HidTransport {
 public:
  virtual ~HidTransport() = default;
  virtual void write(const std::array<std::uint8_t, 64>& report) = 0;
  // An empty result means nothing came within the timeout.
  virtual std::vector<std::uint8_t> read(int timeout_ms) = 0;
};

// The controller on the USB bus (vendor 0x0451, product 0x6401), interrupt endpoints 1.
// Throws Error "no device found" when there is none (on a machine without USB, too).
class LibusbTransport final : public HidTransport {
 public:
  LibusbTransport(std::uint16_t vendor = 0x0451, std::uint16_t product = 0x6401);
  ~LibusbTransport() override;
  void write(const std::array<std::uint8_t, 64>& report) override;
  std::vector<std::uint8_t> read(int timeout_ms) override;
  struct Handles;

 private:
  std::unique_ptr<Handles> h_;
};

namespace dlpc350 {

// A command by its two USB command bytes (the guide's CMD2, CMD3).
struct Command {
  std::uint8_t cmd2, cmd3;
  const char* name;
};
inline constexpr Command read_error_code{0x01, 0x00, "READ_ERROR_CODE"};
inline constexpr Command status_hw{0x1A, 0x0A, "STATUS_HW"};
inline constexpr Command status_sys{0x1A, 0x0B, "STATUS_SYS"};
inline constexpr Command status_main{0x1A, 0x0C, "STATUS_MAIN"};
inline constexpr Command lut_valid{0x1A, 0x1A, "LUT_VALID"};
inline constexpr Command display_mode{0x1A, 0x1B, "DISP_MODE"};
inline constexpr Command trig_out1{0x1A, 0x1D, "TRIG_OUT1_CTL"};
inline constexpr Command pattern_source{0x1A, 0x22, "PAT_DISP_MODE"};
inline constexpr Command pattern_trigger_mode{0x1A, 0x23, "PAT_TRIG_MODE"};
inline constexpr Command pattern_start_stop{0x1A, 0x24, "PAT_START_STOP"};
inline constexpr Command exposure_period{0x1A, 0x29, "PAT_EXPO_PRD"};
inline constexpr Command pattern_config{0x1A, 0x31, "PAT_CONFIG"};
inline constexpr Command mailbox_address{0x1A, 0x32, "MBOX_ADDRESS"};
inline constexpr Command mailbox_control{0x1A, 0x33, "MBOX_CONTROL"};
inline constexpr Command mailbox_data{0x1A, 0x34, "MBOX_DATA"};

// Frames a write (flags 0x40: write, reply wanted) or a read (0xC0) into reports: the
// header (flags, sequence, length of command bytes + payload, little endian), CMD3, CMD2,
// the payload; a message longer than one report continues in further 64-byte reports.
std::vector<std::array<std::uint8_t, 64>> frame_write(const Command& c, std::uint8_t sequence, const std::vector<std::uint8_t>& payload);
std::array<std::uint8_t, 64> frame_read(const Command& c, const std::vector<std::uint8_t>& payload = {});

struct Reply {
  bool nack = false;  // the controller refused the command (flags bit 5)
  std::uint8_t sequence = 0;
  std::vector<std::uint8_t> data;
};
// Parses a reply report; throws Error naming the command for a short or malformed one
// (fewer than 4 bytes, a length beyond the report).
Reply parse_reply(const std::vector<std::uint8_t>& bytes, const Command& c);

// The guide's error codes (READ_ERROR_CODE) in words.
std::string error_text(std::uint8_t code);

// One pattern of the sequence: a bit plane (or a group of planes) of a flash image.
struct PatternEntry {
  int trigger = 0;          // 0 internal, 1 external rising, 2 external falling, 3 none (continue)
  int pattern_number = 0;   // bit plane (1-bit: 0-23) or plane group (8-bit: 0-2)
  int bit_depth = 1;        // 1 to 8
  int leds = 7;             // bit 0 red, 1 green, 2 blue
  bool invert = false, insert_black = true, buffer_swap = false, trigger_out_previous = false;
};
std::uint32_t lut_word(const PatternEntry& e);  // the 24-bit lookup-table word; throws on out-of-range fields

// Where each of our patterns lies in the projector's flash: binary patterns (values 0 and
// 255 only) as 1-bit planes, 24 to an image; others as 8-bit planes, 3 to an image. The
// rig's flash must hold the images in this layout (docs/acquisition.md).
struct FlashLayout {
  std::vector<PatternEntry> entries;
  std::vector<std::uint8_t> image_indices;  // the flash image of each swap
};
FlashLayout flash_layout(const std::vector<std::vector<std::uint8_t>>& images);

struct Status {
  std::uint8_t hardware = 0, system = 0, main = 0;
  bool sequencer_running() const { return main & 0x02; }
  // "" when the hardware status shows no error, else what it shows.
  std::string problems() const;
};

struct Validation {
  std::uint8_t bits = 0;
  bool ok() const { return (bits & 0x03) == 0; }
  std::string problems() const;  // errors and warnings in words
};

}  // namespace dlpc350

// The controller's command set over a transport. Every write asks for the controller's
// acknowledgement; a refusal is read back as its error code and thrown as Error.
class Dlpc350 {
 public:
  explicit Dlpc350(HidTransport& transport, int timeout_ms = 500) : t_(transport), timeout_ms_(timeout_ms) {}
  void write(const dlpc350::Command& c, const std::vector<std::uint8_t>& payload);
  std::vector<std::uint8_t> read(const dlpc350::Command& c, std::size_t expected, const std::vector<std::uint8_t>& payload = {});

  void stop() { write(dlpc350::pattern_start_stop, {0}); }
  void start() { write(dlpc350::pattern_start_stop, {2}); }
  // Pattern-sequence mode from flash images, triggered internally, with trigger output 1
  // (to the camera) active high at the exposure's start; then the lookup tables and a
  // validation. Throws Error with the validation's findings when it fails.
  dlpc350::Validation configure_sequence(const dlpc350::FlashLayout& layout, double exposure_us, double period_us);
  dlpc350::Status status();

 private:
  std::vector<std::uint8_t> exchange(const dlpc350::Command& c, const std::array<std::uint8_t, 64>& report);
  HidTransport& t_;
  int timeout_ms_;
  std::uint8_t sequence_ = 0;
};

// A DLP projector running its own pattern sequence from flash, its trigger output
// exposing the camera (the camera's trigger source is a hardware line): show(0) starts
// the sequence, which then triggers every frame by itself.
class DlpProjector final : public PatternProjector {
 public:
  DlpProjector(HidTransport& transport, const ProjectorSettings& settings) : dlp_(transport), settings_(settings) {}
  void load(const std::vector<std::vector<std::uint8_t>>& images, int width, int height) override;
  void show(std::size_t pattern) override;
  void stop() override { dlp_.stop(); }
  bool hardware_trigger() const override { return true; }
  std::string name() const override { return "DLPC350 projector"; }

 private:
  Dlpc350 dlp_;
  ProjectorSettings settings_;
};

}  // namespace scanpipe
