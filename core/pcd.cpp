// PCD v0.7 (PCL's format): ascii, binary and binary_compressed (LZF, fields stored one
// after another) bodies. Organized PCL clouds (HEIGHT > 1, NaN at invalid pixels) keep
// their valid points only, each with its source pixel, which is how scanpipe represents
// organized scans; organized scans are written back the same way. Floating-point fields
// are written as 32-bit floats, which PCL and Open3D both read (Open3D 0.16 reads 64-bit
// ones as zeros); PLY is the lossless format.
#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>

#include "core/columns.hpp"
#include "core/io.hpp"
#include "core/io_detail.hpp"

namespace scanpipe {
namespace {
using namespace detail;

struct PcdField {
  std::string name;
  char type = 'F';
  int size = 4;
  int count = 1;
};

ScalarType pcd_scalar(char type, int size, const std::string& file, std::size_t line, const std::string& name) {
  if (type == 'F' && size == 4) return ScalarType::Float32;
  if (type == 'F' && size == 8) return ScalarType::Float64;
  if (type == 'I' && size == 1) return ScalarType::Int8;
  if (type == 'U' && size == 1) return ScalarType::UInt8;
  if (type == 'I' && size == 2) return ScalarType::Int16;
  if (type == 'U' && size == 2) return ScalarType::UInt16;
  if (type == 'I' && size == 4) return ScalarType::Int32;
  if (type == 'U' && size == 4) return ScalarType::UInt32;
  throw Error(file, line_at(line), fmt::format("field '{}': unsupported TYPE {} with SIZE {}", name, type, size));
}

char pcd_type_letter(ScalarType t) {
  return t == ScalarType::Float32 || t == ScalarType::Float64 ? 'F'
         : (t == ScalarType::Int8 || t == ScalarType::Int16 || t == ScalarType::Int32) ? 'I'
                                                                                      : 'U';
}

bool is_rgb(const std::string& n) { return n == "rgb" || n == "rgba"; }

// LZF (liblzf's format, as PCL uses it): literal runs and back references. Exactly
// `out.size()` bytes must come out of exactly `in`; anything else is a corrupt body.
void lzf_decompress(std::string_view in, std::vector<char>& out, const std::string& file, std::size_t at) {
  std::size_t ip = 0, op = 0;
  const std::size_t n_in = in.size(), n_out = out.size();
  auto corrupt = [&](const char* why) {
    return Error(file, byte_at(at + ip), fmt::format("binary_compressed body is corrupt: {}", why));
  };
  while (ip < n_in) {
    const unsigned ctrl = static_cast<unsigned char>(in[ip++]);
    if (ctrl < 32) {  // ctrl + 1 literal bytes
      const std::size_t len = ctrl + 1;
      if (len > n_in - ip) throw corrupt("a literal run passes the end of the data");
      if (len > n_out - op) throw corrupt("more data than the uncompressed size");
      std::memcpy(out.data() + op, in.data() + ip, len);
      ip += len;
      op += len;
      continue;
    }
    std::size_t len = ctrl >> 5;
    std::size_t back = (ctrl & 0x1f) << 8;
    if (len == 7) {
      if (ip >= n_in) throw corrupt("a back reference is cut off");
      len += static_cast<unsigned char>(in[ip++]);
    }
    if (ip >= n_in) throw corrupt("a back reference is cut off");
    back += static_cast<unsigned char>(in[ip++]);
    len += 2;
    if (back + 1 > op) throw corrupt("a back reference points before the start");
    if (len > n_out - op) throw corrupt("more data than the uncompressed size");
    const std::size_t ref = op - back - 1;
    for (std::size_t k = 0; k < len; ++k) out[op + k] = out[ref + k];  // may overlap
    op += len;
  }
  if (op != n_out) throw Error(file, byte_at(at), fmt::format("binary_compressed body holds {} bytes, the header declares {}", op, n_out));
}

// The largest output LZF can make of `in` bytes: a 2-byte reference yields at most 264.
constexpr std::size_t kLzfMaxRatio = 132;

struct PcdHeader {
  std::vector<PcdField> fields;
  long long width = -1, height = 1, points = -1;
  int organized_w = 0, organized_h = 0;
  std::string data;
  std::size_t last_line = 0;
  std::size_t body = 0;  // byte offset of the body
};

long long header_count(std::string_view token, const std::string& file, std::size_t ln, const char* key) {
  const long long v = parse_integer(token, file, ln, key);
  if (v < 0) throw Error(file, line_at(ln), fmt::format("{} {} is negative", key, v));
  return v;
}

PcdHeader parse_pcd_header(std::string_view bytes, const std::string& path) {
  PcdHeader h;
  LineReader lines(bytes.data(), bytes.data() + bytes.size());
  std::string_view line;
  std::vector<std::string_view> tok;
  std::vector<std::string> seen;
  auto& fields = h.fields;
  auto need_fields = [&](std::size_t ln, const char* key) {
    if (fields.empty()) throw Error(path, line_at(ln), fmt::format("{} before FIELDS", key));
    if (tok.size() != fields.size() + 1)
      throw Error(path, line_at(ln), fmt::format("{} has {} entries for {} fields", key, tok.size() - 1, fields.size()));
  };
  while (h.data.empty()) {
    if (!lines.next(line)) throw Error(path, "header", "ends before the DATA line (not a PCD file?)");
    const std::size_t ln = lines.line_number();
    split_ws(line, tok);
    if (tok.empty()) continue;
    if (tok[0][0] == '#') {
      if (tok.size() == 4 && tok[1] == "scanpipe_organized") {
        h.organized_w = organized_size(tok[2], path, ln, "organized width");
        h.organized_h = organized_size(tok[3], path, ln, "organized height");
      }
      continue;
    }
    std::string key(tok[0]);
    if (key == "COLUMNS") key = "FIELDS";  // PCD v0.6's name
    if (std::find(seen.begin(), seen.end(), key) != seen.end()) throw Error(path, line_at(ln), fmt::format("a second {} line", key));
    seen.push_back(key);
    if (key == "VERSION" || key == "VIEWPOINT") {
      continue;
    } else if (key == "FIELDS") {
      for (std::size_t i = 1; i < tok.size(); ++i) {
        for (const auto& f : fields)
          if (f.name == tok[i] && f.name != "_") throw Error(path, line_at(ln), fmt::format("field '{}' named twice", tok[i]));
        fields.push_back(PcdField{std::string(tok[i])});
      }
    } else if (key == "SIZE") {
      need_fields(ln, "SIZE");
      for (std::size_t i = 1; i < tok.size(); ++i) {
        const long long v = parse_integer(tok[i], path, ln, "SIZE");
        if (v != 1 && v != 2 && v != 4 && v != 8) throw Error(path, line_at(ln), fmt::format("SIZE {} is not 1, 2, 4 or 8", v));
        fields[i - 1].size = static_cast<int>(v);
      }
    } else if (key == "TYPE") {
      need_fields(ln, "TYPE");
      for (std::size_t i = 1; i < tok.size(); ++i) {
        if (tok[i].size() != 1) throw Error(path, line_at(ln), fmt::format("TYPE '{}' is not I, U or F", tok[i]));
        fields[i - 1].type = tok[i][0];
      }
    } else if (key == "COUNT") {
      need_fields(ln, "COUNT");
      for (std::size_t i = 1; i < tok.size(); ++i) {
        const long long v = parse_integer(tok[i], path, ln, "COUNT");
        if (v < 1 || v > 4096) throw Error(path, line_at(ln), fmt::format("COUNT {} is outside 1..4096", v));
        fields[i - 1].count = static_cast<int>(v);
      }
    } else if (key == "WIDTH" || key == "HEIGHT" || key == "POINTS") {
      if (tok.size() != 2) throw Error(path, line_at(ln), fmt::format("malformed {}", key));
      const long long v = header_count(tok[1], path, ln, key.c_str());
      (key == "WIDTH" ? h.width : key == "HEIGHT" ? h.height : h.points) = v;
    } else if (key == "DATA") {
      if (tok.size() != 2) throw Error(path, line_at(ln), "malformed DATA");
      h.data = std::string(tok[1]);
      if (h.data != "ascii" && h.data != "binary" && h.data != "binary_compressed")
        throw Error(path, line_at(ln), fmt::format("unknown DATA '{}' (ascii, binary or binary_compressed)", h.data));
    } else {
      throw Error(path, line_at(ln), fmt::format("unknown header keyword '{}'", key));
    }
    h.last_line = ln;
  }
  if (fields.empty()) throw Error(path, "header", "no FIELDS");
  if (h.width < 0) throw Error(path, "header", "no WIDTH");
  if (h.height < 1) throw Error(path, "header", "HEIGHT must be at least 1");
  long long product = 0;
  if (__builtin_mul_overflow(h.width, h.height, &product))
    throw Error(path, "header", fmt::format("WIDTH x HEIGHT = {} x {} overflows", h.width, h.height));
  if (h.points < 0) h.points = product;
  if (h.points != product)
    throw Error(path, "header", fmt::format("POINTS {} differs from WIDTH x HEIGHT = {}", h.points, product));
  h.body = static_cast<std::size_t>(lines.position() - bytes.data());
  return h;
}

}  // namespace

PointCloud read_pcd(const std::string& path) {
  const auto bytes = read_file_bytes(path);
  return parse_pcd(bytes.view(), path);
}

PointCloud parse_pcd(std::string_view bytes, const std::string& path) {
  const PcdHeader h = parse_pcd_header(bytes, path);
  const std::size_t n = static_cast<std::size_t>(h.points);
  const std::size_t body = h.body;
  const std::size_t remaining = bytes.size() - body;

  // Flatten COUNT > 1 fields into name_0, name_1 ...; '_' fields are padding.
  std::vector<Property> props;
  std::vector<std::size_t> prop_field;  // for each property, its slot in a text record
  std::size_t rec = 0, slot = 0;
  int rgb_slot = -1;
  std::size_t rgb_offset = 0;
  ScalarType rgb_type = ScalarType::Float32;
  for (const auto& f : h.fields) {
    const ScalarType t = pcd_scalar(f.type, f.size, path, h.last_line, f.name);
    for (int k = 0; k < f.count; ++k) {
      if (f.name != "_") {
        if (is_rgb(f.name) && f.count == 1 && f.size == 4) {
          rgb_slot = static_cast<int>(slot);
          rgb_offset = rec;
          rgb_type = t;
        } else {
          props.push_back({f.count == 1 ? f.name : fmt::format("{}_{}", f.name, k), t, rec});
          prop_field.push_back(slot);
        }
      }
      rec += static_cast<std::size_t>(f.size);
      ++slot;
    }
  }
  // Before anything is allocated: can the body hold what the header declares?
  std::uint32_t packed_size = 0, unpacked_size = 0;
  if (h.data == "ascii") {
    check_record_count(n, remaining, 2 * slot, path, "header", "points");
  } else if (h.data == "binary") {
    if (n > remaining / rec)
      throw Error(path, byte_at(body), fmt::format("truncated binary body: {} points of {} bytes each do not fit in the {} bytes that remain",
                                                   n, rec, remaining));
    if (remaining != n * rec)
      throw Error(path, byte_at(body + n * rec), fmt::format("{} bytes follow the {} points the header declares", remaining - n * rec, n));
  } else {
    if (remaining < 8) throw Error(path, byte_at(body), "binary_compressed body has no size words");
    packed_size = load_scalar<std::uint32_t>(bytes.data() + body, std::endian::native != std::endian::little);
    unpacked_size = load_scalar<std::uint32_t>(bytes.data() + body + 4, std::endian::native != std::endian::little);
    if (packed_size > remaining - 8)
      throw Error(path, byte_at(body), fmt::format("binary_compressed body declares {} bytes, {} remain", packed_size, remaining - 8));
    if (remaining - 8 != packed_size)
      throw Error(path, byte_at(body + 8 + packed_size), fmt::format("{} bytes follow the compressed body", remaining - 8 - packed_size));
    if (n > std::numeric_limits<std::uint32_t>::max() / rec || unpacked_size != n * rec)
      throw Error(path, byte_at(body + 4), fmt::format("uncompressed size {} is not {} points of {} bytes", unpacked_size, n, rec));
    if (unpacked_size > kLzfMaxRatio * static_cast<std::size_t>(packed_size) + 64)
      throw Error(path, byte_at(body + 4), fmt::format("uncompressed size {} cannot come from {} compressed bytes", unpacked_size, packed_size));
  }

  PointCloud c;
  auto cols = bind_columns(c, n, props, true, path);
  if (rgb_slot >= 0) c.colors.assign(n, {0, 0, 0});
  auto set_rgb = [&](std::size_t i, std::uint32_t bits) {
    c.colors[i] = {static_cast<std::uint8_t>((bits >> 16) & 255), static_cast<std::uint8_t>((bits >> 8) & 255),
                   static_cast<std::uint8_t>(bits & 255)};
  };
  std::vector<std::size_t> where(n);  // line or byte of each point, for errors

  if (h.data == "ascii") {
    LineReader lines(bytes.data() + body, bytes.data() + bytes.size());
    std::string_view line;
    std::vector<std::string_view> tok;
    std::size_t i = 0;
    auto line_no = [&] { return h.last_line + lines.line_number(); };
    while (lines.next(line)) {
      split_ws(line, tok);
      if (tok.empty()) continue;
      const std::size_t ln = line_no();
      if (i == n) throw Error(path, line_at(ln), fmt::format("data continues after the {} points the header declares", n));
      if (tok.size() != slot)
        throw Error(path, line_at(ln), fmt::format("point has {} values, the header declares {}", tok.size(), slot));
      for (std::size_t k = 0; k < cols.size(); ++k) {
        const double v = parse_double(tok[prop_field[k]], path, ln, cols[k].name);
        if (!std::isnan(v)) checked_for_type(v, cols[k].type, path, line_at(ln) + " field " + cols[k].name);
        set_value(cols[k], i, as_stored(v, cols[k].type));
      }
      if (rgb_slot >= 0) {
        const double v = parse_double(tok[static_cast<std::size_t>(rgb_slot)], path, ln, "rgb");
        if (rgb_type != ScalarType::Float32) checked_for_type(v, rgb_type, path, line_at(ln) + " field rgb");
        set_rgb(i, rgb_type == ScalarType::Float32 ? std::bit_cast<std::uint32_t>(static_cast<float>(v))
                                                   : static_cast<std::uint32_t>(static_cast<std::int64_t>(v)));
      }
      where[i] = ln;
      ++i;
    }
    if (i < n) throw Error(path, line_at(line_no() + 1), fmt::format("file ends after {} of {} points", i, n));
  } else {
    const bool swap = std::endian::native != std::endian::little;
    const char* records = bytes.data() + body;
    std::vector<char> unpacked;
    if (h.data == "binary_compressed") {
      // PCL stores each field's values for all points together: gather them into records.
      std::vector<char> fieldwise(unpacked_size);
      lzf_decompress(bytes.substr(body + 8, packed_size), fieldwise, path, body + 8);
      unpacked.resize(unpacked_size);
      std::size_t field_start = 0, offset = 0;
      for (const auto& f : h.fields) {
        const std::size_t fb = static_cast<std::size_t>(f.size) * static_cast<std::size_t>(f.count);
        for (std::size_t i = 0; i < n; ++i) std::memcpy(unpacked.data() + i * rec + offset, fieldwise.data() + field_start + i * fb, fb);
        field_start += fb * n;
        offset += fb;
      }
      records = unpacked.data();
    }
    decode_records(records, rec, 0, n, cols, swap);
    if (rgb_slot >= 0)
      for (std::size_t i = 0; i < n; ++i) set_rgb(i, load_scalar<std::uint32_t>(records + i * rec + rgb_offset, swap));
    for (std::size_t i = 0; i < n; ++i) where[i] = body + (h.data == "binary" ? i * rec : 0);
  }

  if (h.height > 1) {
    // PCL marks invalid pixels with NaN: keep the valid ones with their pixel.
    if (h.width > 65535 || h.height > 65535)
      throw Error(path, "header", fmt::format("an organized cloud of {} x {} is no camera image", h.width, h.height));
    std::vector<std::uint32_t> keep;
    std::vector<Eigen::Vector2i> pix;
    const std::size_t w = static_cast<std::size_t>(h.width);
    for (std::size_t i = 0; i < n; ++i)
      if (c.positions[i].allFinite()) {
        keep.push_back(static_cast<std::uint32_t>(i));
        pix.emplace_back(static_cast<int>(i % w), static_cast<int>(i / w));
      }
    PointCloud valid = select(c, keep);
    valid.pixels = std::move(pix);
    valid.width = static_cast<int>(h.width);
    valid.height = static_cast<int>(h.height);
    return valid;
  }
  for (std::size_t i = 0; i < n; ++i)
    if (!c.positions[i].allFinite())
      throw Error(path, h.data == "ascii" ? line_at(where[i]) : byte_at(where[i]),
                  fmt::format("point {} has a NaN or infinite coordinate in an unorganized cloud", i));
  c.width = h.organized_w;
  c.height = h.organized_h;
  return c;
}

namespace {
// An organized scan as PCL stores it: one record per camera pixel, row by row, NaN where
// the pixel has no point. Returns false (the cloud is written unorganized, with its pixel
// fields) when two points share a pixel or a pixel lies outside the image.
bool to_grid(const PointCloud& c, PointCloud& grid) {
  if (!c.organized()) return false;
  const std::size_t w = static_cast<std::size_t>(c.width), cells = w * static_cast<std::size_t>(c.height);
  std::vector<std::uint32_t> at(cells, std::numeric_limits<std::uint32_t>::max());
  for (std::size_t i = 0; i < c.size(); ++i) {
    const auto& p = c.pixels[i];
    if (p.x() < 0 || p.y() < 0 || p.x() >= c.width || p.y() >= c.height) return false;
    auto& slot = at[static_cast<std::size_t>(p.y()) * w + static_cast<std::size_t>(p.x())];
    if (slot != std::numeric_limits<std::uint32_t>::max()) return false;
    slot = static_cast<std::uint32_t>(i);
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  grid = PointCloud{};
  grid.storage = c.storage;
  grid.width = c.width;
  grid.height = c.height;
  grid.positions.assign(cells, Eigen::Vector3d::Constant(nan));
  if (c.has_normals()) grid.normals.assign(cells, Eigen::Vector3d::Constant(nan));
  if (!c.colors.empty()) grid.colors.assign(cells, {0, 0, 0});
  if (!c.intensity.empty()) grid.intensity.assign(cells, nan);
  if (!c.quality.empty()) grid.quality.assign(cells, nan);
  if (!c.view_ids.empty()) grid.view_ids.assign(cells, 0);
  for (const auto& e : c.extras) {
    const bool real = e.type == ScalarType::Float32 || e.type == ScalarType::Float64;
    grid.extras.push_back(ScalarField{e.name, e.type, std::vector<double>(cells, real ? nan : 0.0)});
  }
  for (std::size_t k = 0; k < cells; ++k) {
    const std::uint32_t i = at[k];
    if (i == std::numeric_limits<std::uint32_t>::max()) continue;
    grid.positions[k] = c.positions[i];
    if (c.has_normals()) grid.normals[k] = c.normals[i];
    if (!c.colors.empty()) grid.colors[k] = c.colors[i];
    if (!c.intensity.empty()) grid.intensity[k] = c.intensity[i];
    if (!c.quality.empty()) grid.quality[k] = c.quality[i];
    if (!c.view_ids.empty()) grid.view_ids[k] = c.view_ids[i];
    for (std::size_t e = 0; e < c.extras.size(); ++e) grid.extras[e].values[k] = c.extras[e].values[i];
  }
  return true;
}
}  // namespace

void write_pcd(const std::string& path, const PointCloud& cloud, const WriteOptions& opt) {
  check_consistent(cloud, path);
  PointCloud grid;
  const bool organized = to_grid(cloud, grid);
  const PointCloud& c = organized ? grid : cloud;
  auto cols = columns_of(c, true);
  for (auto& col : cols)  // Open3D 0.16 reads F 8 as zeros; PCL and Open3D both read F 4
    if (col.type == ScalarType::Float64) col.type = ScalarType::Float32;
  std::size_t off = 0;
  for (auto& col : cols) {
    col.offset = off;
    off += scalar_size(col.type);
  }
  const bool rgb = !c.colors.empty();
  std::string names, sizes, types, counts;
  for (const auto& col : cols) {
    names += " " + col.name;
    sizes += fmt::format(" {}", scalar_size(col.type));
    types += fmt::format(" {}", pcd_type_letter(col.type));
    counts += " 1";
  }
  std::size_t rec = record_size(cols);
  const std::size_t rgb_offset = rec;
  if (rgb) {  // packed 0x00RRGGBB; as U 4 so ascii files never print denormal floats
    names += " rgb";
    sizes += " 4";
    types += " U";
    counts += " 1";
    rec += 4;
  }
  std::string head = "# .PCD v0.7 - Point Cloud Data file format (written by scanpipe)\n";
  if (c.width > 0 && c.height > 0 && !organized) head += fmt::format("# scanpipe_organized {} {}\n", c.width, c.height);
  head += detail::comment_lines(opt.comments, "# ");
  head += "VERSION 0.7\nFIELDS" + names + "\nSIZE" + sizes + "\nTYPE" + types + "\nCOUNT" + counts + "\n";
  const std::size_t width = organized ? static_cast<std::size_t>(c.width) : c.size();
  const std::size_t height = organized ? static_cast<std::size_t>(c.height) : 1;
  head += fmt::format("WIDTH {}\nHEIGHT {}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {}\nDATA {}\n", width, height, c.size(),
                      opt.binary ? "binary" : "ascii");
  auto packed = [&](std::size_t i) {
    return (std::uint32_t{c.colors[i][0]} << 16) | (std::uint32_t{c.colors[i][1]} << 8) | c.colors[i][2];
  };
  write_file_atomically(path, [&](std::FILE* f) {
    write_all(f, head.data(), head.size(), path);
    constexpr std::size_t chunk = 1 << 15;
    if (opt.binary) {
      const bool swap = std::endian::native != std::endian::little;
      std::vector<char> buf(chunk * rec);
      for (std::size_t first = 0; first < c.size(); first += chunk) {
        const std::size_t n = std::min(chunk, c.size() - first);
        encode_records(buf.data(), rec, first, n, cols, swap);
        if (rgb)
          for (std::size_t i = 0; i < n; ++i) {
            const std::uint32_t bits = packed(first + i);
            std::memcpy(buf.data() + i * rec + rgb_offset, &bits, 4);
          }
        write_all(f, buf.data(), n * rec, path);
      }
    } else {
      std::string out;
      for (std::size_t i = 0; i < c.size(); ++i) {
        append_text_record(out, cols, i);
        if (rgb) fmt::format_to(std::back_inserter(out), " {}", packed(i));
        out += '\n';
        flush_text(f, out, path);
      }
      write_all(f, out.data(), out.size(), path);
    }
  });
}

}  // namespace scanpipe
