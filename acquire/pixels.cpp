#include "acquire/pixels.hpp"

#include <fmt/format.h>

#include "core/error.hpp"

namespace scanpipe {

PixelLayout pixel_layout(const std::string& f) {
  if (f == "Mono8") return {8, 1};
  if (f == "Mono10") return {10, 2};
  if (f == "Mono12") return {12, 2};
  if (f == "Mono16") return {16, 2};
  if (f == "Mono10Packed" || f == "Mono12Packed") return {f == "Mono10Packed" ? 10 : 12, 1.5};
  if (f == "Mono10p") return {10, 1.25};
  if (f == "Mono12p") return {12, 1.5};
  return {0, 0};
}

bool is_supported_pixel_format(const std::string& f) { return pixel_layout(f).bit_depth > 0; }

namespace {
std::size_t wire_bytes(const PixelLayout& l, std::size_t n) {
  // Packed formats end on a whole byte (a half-filled last group counts whole).
  if (l.bytes == 1.5) return (n + 1) / 2 * 3;
  if (l.bytes == 1.25) return (n * 10 + 7) / 8;
  return n * static_cast<std::size_t>(l.bytes);
}

// GigE Vision Mono1xPacked: [p0 high bits][p0 low | p1 low << 4][p1 high bits].
void unpack_gige(const std::uint8_t* d, std::size_t n, int bits, std::uint16_t* out) {
  const int low = bits - 8;  // bits in the shared byte's nibbles (2 or 4)
  const unsigned mask = (1u << low) - 1;
  for (std::size_t i = 0; i < n; i += 2) {
    const std::uint8_t* g = d + i / 2 * 3;
    out[i] = static_cast<std::uint16_t>((g[0] << low) | (g[1] & mask));
    if (i + 1 < n) out[i + 1] = static_cast<std::uint16_t>((g[2] << low) | ((g[1] >> 4) & mask));
  }
}

// PFNC Mono10p/Mono12p: pixel i in bits [bits*i, bits*(i+1)) of a little-endian stream.
void unpack_lsb(const std::uint8_t* d, std::size_t n, int bits, std::uint16_t* out) {
  const unsigned mask = (1u << bits) - 1;
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t bit = i * static_cast<std::size_t>(bits), byte = bit / 8;
    const unsigned word = d[byte] | (d[byte + 1] << 8) | (bit % 8 + bits > 16 ? d[byte + 2] << 16 : 0);
    out[i] = static_cast<std::uint16_t>((word >> (bit % 8)) & mask);
  }
}
}  // namespace

std::vector<std::uint16_t> unpack_pixels(const std::string& f, const std::uint8_t* data, std::size_t size, int width, int height,
                                         const std::string& source) {
  const PixelLayout l = pixel_layout(f);
  if (!l.bit_depth) throw Error(source, "PixelFormat", fmt::format("{} is not a monochrome format scanpipe reads", f));
  const std::size_t n = static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  const std::size_t need = wire_bytes(l, n);
  if (size < need) throw Error(source, "frame", fmt::format("{} bytes for {}x{} {}, {} needed", size, width, height, f, need));
  std::vector<std::uint16_t> out(n);
  if (l.bytes == 1) {
    for (std::size_t i = 0; i < n; ++i) out[i] = data[i];
  } else if (l.bytes == 2) {
    const unsigned mask = (1u << l.bit_depth) - 1;  // padding bits above the depth are not image
    for (std::size_t i = 0; i < n; ++i) out[i] = static_cast<std::uint16_t>((data[2 * i] | (data[2 * i + 1] << 8)) & mask);
  } else if (f == "Mono10Packed" || f == "Mono12Packed") {
    unpack_gige(data, n, l.bit_depth, out.data());
  } else {
    // The stream reader looks up to two bytes ahead: copy the tail so it never reads past.
    std::vector<std::uint8_t> padded(data, data + need);
    padded.resize(need + 2, 0);
    unpack_lsb(padded.data(), n, l.bit_depth, out.data());
  }
  return out;
}

std::vector<std::uint8_t> pack_pixels(const std::string& f, const std::vector<std::uint16_t>& px) {
  const PixelLayout l = pixel_layout(f);
  if (!l.bit_depth) throw Error("", "PixelFormat", fmt::format("{} is not a monochrome format scanpipe reads", f));
  const unsigned limit = (1u << l.bit_depth) - 1;
  for (std::size_t i = 0; i < px.size(); ++i)
    if (px[i] > limit) throw Error("", "pixel", fmt::format("{} at {} does not fit {}", px[i], i, f));
  std::vector<std::uint8_t> out(wire_bytes(l, px.size()), 0);
  const int bits = l.bit_depth;
  for (std::size_t i = 0; i < px.size(); ++i) {
    const unsigned v = px[i];
    if (l.bytes == 1) {
      out[i] = static_cast<std::uint8_t>(v);
    } else if (l.bytes == 2) {
      out[2 * i] = static_cast<std::uint8_t>(v & 0xff);
      out[2 * i + 1] = static_cast<std::uint8_t>(v >> 8);
    } else if (f == "Mono10Packed" || f == "Mono12Packed") {
      const int low = bits - 8;
      std::uint8_t* g = &out[i / 2 * 3];
      g[i % 2 ? 2 : 0] = static_cast<std::uint8_t>(v >> low);
      g[1] |= static_cast<std::uint8_t>((v & ((1u << low) - 1)) << (i % 2 ? 4 : 0));
    } else {
      const std::size_t bit = i * static_cast<std::size_t>(bits);
      for (int b = 0; b < bits; ++b)
        if (v >> b & 1u) out[(bit + static_cast<std::size_t>(b)) / 8] |= static_cast<std::uint8_t>(1u << ((bit + static_cast<std::size_t>(b)) % 8));
    }
  }
  return out;
}

}  // namespace scanpipe
