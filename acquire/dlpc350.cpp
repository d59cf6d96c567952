#include "acquire/dlpc350.hpp"

#include <libusb-1.0/libusb.h>

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "core/error.hpp"

namespace scanpipe {

// ---------------------------------------------------------------- the USB transport

struct LibusbTransport::Handles {
  libusb_context* ctx = nullptr;
  libusb_device_handle* dev = nullptr;
  bool claimed = false;
  ~Handles() {
    if (claimed) libusb_release_interface(dev, 0);
    if (dev) libusb_close(dev);
    if (ctx) libusb_exit(ctx);
  }
};

namespace {
constexpr unsigned char endpoint_out = 0x01, endpoint_in = 0x81;
std::string usb_name(std::uint16_t vendor, std::uint16_t product) { return fmt::format("DLPC350 (USB {:04x}:{:04x})", vendor, product); }
}  // namespace

LibusbTransport::LibusbTransport(std::uint16_t vendor, std::uint16_t product) : h_(std::make_unique<Handles>()) {
  const std::string who = usb_name(vendor, product);
  if (const int rc = libusb_init(&h_->ctx); rc != 0) {
    h_->ctx = nullptr;
    throw Error("", who, fmt::format("no device found (USB unavailable: {})", libusb_strerror(rc)));
  }
  h_->dev = libusb_open_device_with_vid_pid(h_->ctx, vendor, product);
  if (!h_->dev) throw Error("", who, "no device found");
  libusb_set_auto_detach_kernel_driver(h_->dev, 1);  // the HID driver holds it otherwise
  if (const int rc = libusb_claim_interface(h_->dev, 0); rc != 0)
    throw Error("", who, fmt::format("cannot claim its interface: {}", libusb_strerror(rc)));
  h_->claimed = true;
}

LibusbTransport::~LibusbTransport() = default;

void LibusbTransport::write(const std::array<std::uint8_t, 64>& report) {
  int sent = 0;
  auto* data = const_cast<unsigned char*>(report.data());
  if (const int rc = libusb_interrupt_transfer(h_->dev, endpoint_out, data, 64, &sent, 1000); rc != 0 || sent != 64)
    throw Error("", "DLPC350", fmt::format("USB write failed: {}", rc ? libusb_strerror(rc) : "short transfer"));
}

std::vector<std::uint8_t> LibusbTransport::read(int timeout_ms) {
  std::vector<std::uint8_t> in(64);
  int got = 0;
  const int rc = libusb_interrupt_transfer(h_->dev, endpoint_in, in.data(), 64, &got, static_cast<unsigned>(timeout_ms));
  if (rc == LIBUSB_ERROR_TIMEOUT) return {};
  if (rc != 0) throw Error("", "DLPC350", fmt::format("USB read failed: {}", libusb_strerror(rc)));
  in.resize(static_cast<std::size_t>(got));
  return in;
}

// ---------------------------------------------------------------- framing

namespace dlpc350 {

namespace {
constexpr std::uint8_t flag_read = 0x80, flag_reply = 0x40, flag_nack = 0x20;
constexpr std::size_t header = 4;  // flags, sequence, length (2)

std::array<std::uint8_t, 64> first_report(std::uint8_t flags, std::uint8_t sequence, const Command& c, const std::vector<std::uint8_t>& payload,
                                          std::size_t& taken) {
  std::array<std::uint8_t, 64> r{};
  const std::size_t length = 2 + payload.size();
  r[0] = flags;
  r[1] = sequence;
  r[2] = static_cast<std::uint8_t>(length & 0xff);
  r[3] = static_cast<std::uint8_t>(length >> 8);
  r[4] = c.cmd3;  // the command word CMD2 << 8 | CMD3, little endian
  r[5] = c.cmd2;
  taken = std::min(payload.size(), r.size() - header - 2);
  std::copy_n(payload.begin(), taken, r.begin() + header + 2);
  return r;
}
}  // namespace

std::vector<std::array<std::uint8_t, 64>> frame_write(const Command& c, std::uint8_t sequence, const std::vector<std::uint8_t>& payload) {
  if (payload.size() + 2 > 0xffff) throw Error("", c.name, fmt::format("a payload of {} bytes is too long", payload.size()));
  std::size_t at = 0;
  std::vector<std::array<std::uint8_t, 64>> out{first_report(flag_reply, sequence, c, payload, at)};
  while (at < payload.size()) {  // continuation reports carry data only
    std::array<std::uint8_t, 64> r{};
    const std::size_t n = std::min(payload.size() - at, r.size());
    std::copy_n(payload.begin() + static_cast<std::ptrdiff_t>(at), n, r.begin());
    at += n;
    out.push_back(r);
  }
  return out;
}

std::array<std::uint8_t, 64> frame_read(const Command& c, const std::vector<std::uint8_t>& payload) {
  std::size_t taken = 0;
  if (payload.size() > 64 - header - 2) throw Error("", c.name, "a read's parameters fit one report");
  return first_report(flag_read | flag_reply, 0, c, payload, taken);
}

Reply parse_reply(const std::vector<std::uint8_t>& b, const Command& c) {
  if (b.size() < header) throw Error("", fmt::format("DLPC350 {}", c.name), fmt::format("a short reply of {} bytes (4 at least)", b.size()));
  Reply r;
  r.nack = b[0] & flag_nack;
  r.sequence = b[1];
  const std::size_t length = b[2] | (b[3] << 8);
  if (length > b.size() - header)
    throw Error("", fmt::format("DLPC350 {}", c.name), fmt::format("the reply says {} bytes of data and carries {}", length, b.size() - header));
  r.data.assign(b.begin() + header, b.begin() + static_cast<std::ptrdiff_t>(header + length));
  return r;
}

std::string error_text(std::uint8_t code) {
  static const char* const text[] = {"no error",
                                     "batch file checksum error",
                                     "device failure",
                                     "invalid command number",
                                     "incompatible controller and DMD",
                                     "command not allowed in the current mode",
                                     "invalid command parameter",
                                     "item referred to by the parameter is not present",
                                     "out of resource (RAM or flash)",
                                     "invalid BMP compression type",
                                     "pattern bit number out of range",
                                     "pattern BMP not present in flash",
                                     "pattern dark time out of range",
                                     "signal delay parameter out of range",
                                     "pattern exposure time out of range",
                                     "pattern number out of range",
                                     "invalid pattern definition",
                                     "pattern image memory address out of range"};
  if (code < std::size(text)) return text[code];
  if (code == 255) return "internal error";
  return fmt::format("unknown error code {}", code);
}

std::uint32_t lut_word(const PatternEntry& e) {
  auto range = [](int v, int lo, int hi, const char* what) {
    if (v < lo || v > hi) throw Error("", "DLPC350 pattern entry", fmt::format("{} {} is outside {}..{}", what, v, lo, hi));
    return static_cast<std::uint32_t>(v);
  };
  // Bits 1:0 trigger, 7:2 pattern number, 11:8 bit depth, 14:12 LEDs, 16 invert,
  // 17 black fill after, 18 buffer swap, 19 trigger out continues from the previous.
  std::uint32_t w = range(e.trigger, 0, 3, "trigger type");
  w |= range(e.pattern_number, 0, e.bit_depth == 1 ? 25 : 24 / e.bit_depth - 1, "pattern number") << 2;
  w |= range(e.bit_depth, 1, 8, "bit depth") << 8;
  w |= range(e.leds, 0, 7, "LED select") << 12;
  if (e.trigger_out_previous && e.insert_black) throw Error("", "DLPC350 pattern entry", "a black fill cannot go with a shared trigger out");
  w |= (e.invert ? 1u : 0u) << 16 | (e.insert_black ? 1u : 0u) << 17 | (e.buffer_swap ? 1u : 0u) << 18 | (e.trigger_out_previous ? 1u : 0u) << 19;
  return w;
}

FlashLayout flash_layout(const std::vector<std::vector<std::uint8_t>>& images) {
  FlashLayout out;
  int image = -1, used_bits = 24;  // bits used of the current 24-bit flash image
  for (const auto& img : images) {
    const bool binary = std::all_of(img.begin(), img.end(), [](std::uint8_t v) { return v == 0 || v == 255; });
    const int depth = binary ? 1 : 8;
    PatternEntry e;
    e.bit_depth = depth;
    e.trigger = 0;  // internal timing throughout: the exposure and period set the pace
    used_bits = (used_bits + depth - 1) / depth * depth;  // an 8-bit plane group starts on a byte
    if (used_bits + depth > 24) {  // the next flash image: a buffer swap
      ++image;
      used_bits = 0;
      e.buffer_swap = true;
      out.image_indices.push_back(static_cast<std::uint8_t>(image));
    }
    e.pattern_number = used_bits / depth;
    used_bits += depth;
    out.entries.push_back(e);
  }
  if (out.entries.size() > 128) throw Error("", "DLPC350 sequence", fmt::format("{} patterns; the lookup table holds 128", out.entries.size()));
  if (out.image_indices.size() > 64) throw Error("", "DLPC350 sequence", fmt::format("{} flash images; the image table holds 64", out.image_indices.size()));
  return out;
}

std::string Status::problems() const {
  std::vector<std::string> p;
  if (!(hardware & 0x01)) p.emplace_back("initialization failed");
  if (hardware & 0x04) p.emplace_back("DRC error");
  if (hardware & 0x08) p.emplace_back("forced buffer swap error");
  if (hardware & 0x40) p.emplace_back("sequencer abort");
  if (hardware & 0x80) p.emplace_back("sequencer error");
  return fmt::format("{}", fmt::join(p, ", "));
}

std::string Validation::problems() const {
  static const char* const what[] = {"exposure or frame period invalid", "pattern numbers in the lookup table invalid",
                                     "trigger out 1 requested continuously or black sectors overlap", "post vector not inserted before an externally triggered one",
                                     "frame period and exposure differ by less than 230 us"};
  std::vector<std::string> p;
  for (int b = 0; b < 5; ++b)
    if (bits >> b & 1) p.emplace_back(what[b]);
  return fmt::format("{}", fmt::join(p, "; "));
}

}  // namespace dlpc350

// ---------------------------------------------------------------- the controller

using namespace dlpc350;

std::vector<std::uint8_t> Dlpc350::exchange(const Command& c, const std::array<std::uint8_t, 64>& report) {
  t_.write(report);
  const auto in = t_.read(timeout_ms_);
  if (in.empty()) throw Error("", fmt::format("DLPC350 {}", c.name), fmt::format("no reply within {} ms", timeout_ms_));
  return in;
}

void Dlpc350::write(const Command& c, const std::vector<std::uint8_t>& payload) {
  const std::uint8_t seq = sequence_++;
  const auto reports = frame_write(c, seq, payload);
  for (std::size_t i = 0; i + 1 < reports.size(); ++i) t_.write(reports[i]);
  const Reply r = parse_reply(exchange(c, reports.back()), c);  // the acknowledgement follows the last report
  if (r.sequence != seq)
    throw Error("", fmt::format("DLPC350 {}", c.name), fmt::format("the acknowledgement carries sequence {}, {} was sent", r.sequence, seq));
  if (r.nack) {
    const Reply e = parse_reply(exchange(read_error_code, frame_read(read_error_code)), read_error_code);
    const std::string why = e.data.empty() ? "no error code given" : error_text(e.data[0]);
    throw Error("", fmt::format("DLPC350 {}", c.name), fmt::format("refused: {}", why));
  }
}

std::vector<std::uint8_t> Dlpc350::read(const Command& c, std::size_t expected, const std::vector<std::uint8_t>& payload) {
  const Reply r = parse_reply(exchange(c, frame_read(c, payload)), c);
  if (r.nack) throw Error("", fmt::format("DLPC350 {}", c.name), "the read was refused");
  if (r.data.size() < expected)
    throw Error("", fmt::format("DLPC350 {}", c.name), fmt::format("{} bytes of data, {} expected", r.data.size(), expected));
  return r.data;
}

namespace {
std::vector<std::uint8_t> le32(std::uint32_t a, std::uint32_t b) {
  return {static_cast<std::uint8_t>(a), static_cast<std::uint8_t>(a >> 8), static_cast<std::uint8_t>(a >> 16), static_cast<std::uint8_t>(a >> 24),
          static_cast<std::uint8_t>(b), static_cast<std::uint8_t>(b >> 8), static_cast<std::uint8_t>(b >> 16), static_cast<std::uint8_t>(b >> 24)};
}
}  // namespace

Validation Dlpc350::configure_sequence(const FlashLayout& layout, double exposure_us, double period_us) {
  if (layout.entries.empty()) throw Error("", "DLPC350 sequence", "no pattern to show");
  if (!(exposure_us >= 1 && period_us >= exposure_us && period_us < 4.2e9))
    throw Error("", "DLPC350 exposure", fmt::format("exposure {} us and period {} us: need 1 <= exposure <= period", exposure_us, period_us));
  stop();  // the guide: stop the sequence before changing it
  write(display_mode, {1});            // pattern-sequence mode
  write(pattern_source, {3});          // from flash
  write(pattern_trigger_mode, {1});    // internally (or externally) triggered
  write(exposure_period, le32(static_cast<std::uint32_t>(std::lround(exposure_us)), static_cast<std::uint32_t>(std::lround(period_us))));
  write(trig_out1, {0x00, 0xBB, 0xBB});  // active high, no edge delay (0xBB is 0 us)
  const auto n = static_cast<std::uint8_t>(layout.entries.size() - 1);
  write(pattern_config, {n, 0, n, static_cast<std::uint8_t>(layout.image_indices.size() - 1)});  // once, not repeated
  write(mailbox_control, {2});  // the pattern table
  write(mailbox_address, {0});
  std::vector<std::uint8_t> words;
  for (const PatternEntry& e : layout.entries) {
    const std::uint32_t w = lut_word(e);
    words.insert(words.end(), {static_cast<std::uint8_t>(w), static_cast<std::uint8_t>(w >> 8), static_cast<std::uint8_t>(w >> 16)});
  }
  write(mailbox_data, words);
  write(mailbox_control, {1});  // the image table
  write(mailbox_address, {0});
  write(mailbox_data, layout.image_indices);
  write(mailbox_control, {0});  // closed
  write(lut_valid, {0});  // the guide's command carries one (ignored) byte
  for (int poll = 0;; ++poll) {  // bit 7 is set while the controller is still validating
    const auto v = read(lut_valid, 1);
    if (!(v[0] & 0x80)) {
      const Validation result{v[0]};
      if (!result.ok()) throw Error("", "DLPC350 sequence", "validation failed: " + result.problems());
      return result;
    }
    if (poll == 100) throw Error("", "DLPC350 LUT_VALID", "still validating after 100 polls");
  }
}

Status Dlpc350::status() {
  Status s;
  s.hardware = read(status_hw, 1)[0];
  s.system = read(status_sys, 1)[0];
  s.main = read(status_main, 1)[0];
  return s;
}

void DlpProjector::load(const std::vector<std::vector<std::uint8_t>>& images, int /*width*/, int /*height*/) {
  dlp_.configure_sequence(flash_layout(images), settings_.exposure_us, settings_.period_us);
}

void DlpProjector::show(std::size_t pattern) {
  if (pattern != 0) return;  // the controller steps through the sequence by itself
  dlp_.start();
  const Status s = dlp_.status();
  if (const std::string p = s.problems(); !p.empty()) throw Error("", name(), "after start: " + p);
}

}  // namespace scanpipe
