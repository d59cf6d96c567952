#pragma once
// Monochrome pixel formats as cameras send them, unpacked into 16-bit values. GigE
// Vision's legacy packed formats (Mono10Packed, Mono12Packed: two pixels in three bytes,
// high bits in the outer bytes) differ from the PFNC ones (Mono10p, Mono12p: a
// little-endian bit stream); both are common on machine-vision cameras.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace scanpipe {

struct PixelLayout {
  int bit_depth = 8;     // bits a pixel carries
  double bytes = 1;      // bytes a pixel takes on the wire
};

// The layout of a format name, or nullopt-like {0, 0} for a format scanpipe cannot read
// (colour, Bayer).
PixelLayout pixel_layout(const std::string& format);
bool is_supported_pixel_format(const std::string& format);

// Unpacks width * height pixels; throws Error naming `source` when `size` is too small.
std::vector<std::uint16_t> unpack_pixels(const std::string& format, const std::uint8_t* data, std::size_t size, int width, int height,
                                         const std::string& source);

// The inverse, for tests and the simulator: values must fit the format's bit depth.
std::vector<std::uint8_t> pack_pixels(const std::string& format, const std::vector<std::uint16_t>& pixels);

}  // namespace scanpipe
