// PCD v0.7 (PCL's format): ascii and binary bodies. binary_compressed is refused with a
// clear error. Organized PCL clouds (HEIGHT > 1) keep their valid points only, each with
// its source pixel, which is how scanpipe represents organized scans.
#include <bit>
#include <cmath>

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

}  // namespace

PointCloud read_pcd(const std::string& path) {
  const auto bytes = read_file_bytes(path);
  LineReader lines(bytes.data(), bytes.data() + bytes.size());
  std::string_view line;
  std::vector<std::string_view> tok;
  std::vector<PcdField> fields;
  long long width = -1, height = 1, points = -1;
  int organized_w = 0, organized_h = 0;
  std::string data;
  std::size_t header_lines = 0;
  auto need_fields = [&](std::size_t ln, const char* key) {
    if (fields.empty()) throw Error(path, line_at(ln), fmt::format("{} before FIELDS", key));
    if (tok.size() != fields.size() + 1)
      throw Error(path, line_at(ln), fmt::format("{} has {} entries for {} fields", key, tok.size() - 1, fields.size()));
  };
  while (data.empty()) {
    if (!lines.next(line)) throw Error(path, "header", "ends before the DATA line (not a PCD file?)");
    const std::size_t ln = lines.line_number();
    split_ws(line, tok);
    if (tok.empty()) continue;
    if (tok[0][0] == '#') {
      if (tok.size() == 4 && tok[1] == "scanpipe_organized") {
        organized_w = static_cast<int>(parse_integer(tok[2], path, ln, "organized width"));
        organized_h = static_cast<int>(parse_integer(tok[3], path, ln, "organized height"));
      }
      continue;
    }
    const std::string key(tok[0]);
    if (key == "VERSION") continue;
    if (key == "FIELDS" || key == "COLUMNS") {
      fields.clear();
      for (std::size_t i = 1; i < tok.size(); ++i) fields.push_back(PcdField{std::string(tok[i])});
    } else if (key == "SIZE") {
      need_fields(ln, "SIZE");
      for (std::size_t i = 1; i < tok.size(); ++i) fields[i - 1].size = static_cast<int>(parse_integer(tok[i], path, ln, "SIZE"));
    } else if (key == "TYPE") {
      need_fields(ln, "TYPE");
      for (std::size_t i = 1; i < tok.size(); ++i) {
        if (tok[i].size() != 1) throw Error(path, line_at(ln), fmt::format("TYPE '{}' is not I, U or F", tok[i]));
        fields[i - 1].type = tok[i][0];
      }
    } else if (key == "COUNT") {
      need_fields(ln, "COUNT");
      for (std::size_t i = 1; i < tok.size(); ++i) {
        fields[i - 1].count = static_cast<int>(parse_integer(tok[i], path, ln, "COUNT"));
        if (fields[i - 1].count < 1) throw Error(path, line_at(ln), "COUNT below 1");
      }
    } else if (key == "WIDTH") {
      if (tok.size() != 2) throw Error(path, line_at(ln), "malformed WIDTH");
      width = parse_integer(tok[1], path, ln, "WIDTH");
    } else if (key == "HEIGHT") {
      if (tok.size() != 2) throw Error(path, line_at(ln), "malformed HEIGHT");
      height = parse_integer(tok[1], path, ln, "HEIGHT");
    } else if (key == "VIEWPOINT") {
      continue;
    } else if (key == "POINTS") {
      if (tok.size() != 2) throw Error(path, line_at(ln), "malformed POINTS");
      points = parse_integer(tok[1], path, ln, "POINTS");
    } else if (key == "DATA") {
      if (tok.size() != 2) throw Error(path, line_at(ln), "malformed DATA");
      data = std::string(tok[1]);
      if (data != "ascii" && data != "binary") {
        if (data == "binary_compressed")
          throw Error(path, line_at(ln), "DATA binary_compressed is not supported; save as binary or ascii");
        throw Error(path, line_at(ln), fmt::format("unknown DATA '{}'", data));
      }
    } else {
      throw Error(path, line_at(ln), fmt::format("unknown header keyword '{}'", key));
    }
    header_lines = ln;
  }
  if (fields.empty()) throw Error(path, "header", "no FIELDS");
  if (width < 0 || height < 1) throw Error(path, "header", "missing or invalid WIDTH/HEIGHT");
  if (points < 0) points = width * height;
  if (points != width * height)
    throw Error(path, "header", fmt::format("POINTS {} differs from WIDTH x HEIGHT = {}", points, width * height));
  const std::size_t n = static_cast<std::size_t>(points);

  // Flatten COUNT > 1 fields into name_0, name_1 ...; '_' fields are padding.
  std::vector<Property> props;
  std::vector<std::size_t> prop_field;  // for each property, its slot in a text record
  std::size_t rec = 0, slot = 0;
  int rgb_slot = -1;
  std::size_t rgb_offset = 0;
  ScalarType rgb_type = ScalarType::Float32;
  for (const auto& f : fields) {
    const ScalarType t = pcd_scalar(f.type, f.size, path, header_lines, f.name);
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
  PointCloud c;
  auto cols = bind_columns(c, n, props, true, path);
  if (rgb_slot >= 0) c.colors.assign(n, {0, 0, 0});
  auto set_rgb = [&](std::size_t i, std::uint32_t bits) {
    c.colors[i] = {static_cast<std::uint8_t>((bits >> 16) & 255), static_cast<std::uint8_t>((bits >> 8) & 255),
                   static_cast<std::uint8_t>(bits & 255)};
  };
  const std::size_t body = static_cast<std::size_t>(lines.position() - bytes.data());
  std::vector<std::size_t> where(n);  // line or byte of each point, for errors

  if (data == "ascii") {
    std::size_t i = 0;
    while (i < n) {
      if (!lines.next(line))
        throw Error(path, line_at(lines.line_number() + 1), fmt::format("file ends after {} of {} points", i, n));
      split_ws(line, tok);
      if (tok.empty()) continue;
      const std::size_t ln = lines.line_number();
      if (tok.size() != slot)
        throw Error(path, line_at(ln), fmt::format("point has {} values, the header declares {}", tok.size(), slot));
      for (std::size_t k = 0; k < cols.size(); ++k) {
        const double v = parse_double(tok[prop_field[k]], path, ln, cols[k].name);
        if (!std::isnan(v)) checked_for_type(v, cols[k].type, path, line_at(ln) + " field " + cols[k].name);
        set_value(cols[k], i, as_stored(v, cols[k].type));
      }
      if (rgb_slot >= 0) {
        const double v = parse_double(tok[static_cast<std::size_t>(rgb_slot)], path, ln, "rgb");
        set_rgb(i, rgb_type == ScalarType::Float32 ? std::bit_cast<std::uint32_t>(static_cast<float>(v))
                                                   : static_cast<std::uint32_t>(v));
      }
      where[i] = ln;
      ++i;
    }
  } else {
    if (rec == 0 || (bytes.size() - body) / rec < n)
      throw Error(path, byte_at(body),
                  fmt::format("truncated binary body: {} points of {} bytes need {} bytes, {} remain", n, rec, n * rec,
                              bytes.size() - body));
    const bool swap = std::endian::native != std::endian::little;
    decode_records(bytes.data() + body, rec, 0, n, cols, swap);
    if (rgb_slot >= 0)
      for (std::size_t i = 0; i < n; ++i) set_rgb(i, load_scalar<std::uint32_t>(bytes.data() + body + i * rec + rgb_offset, swap));
    for (std::size_t i = 0; i < n; ++i) where[i] = body + i * rec;
  }

  if (height > 1) {
    // PCL marks invalid pixels with NaN: keep the valid ones with their pixel.
    std::vector<std::uint32_t> keep;
    std::vector<Eigen::Vector2i> pix;
    for (std::size_t i = 0; i < n; ++i)
      if (c.positions[i].allFinite()) {
        keep.push_back(static_cast<std::uint32_t>(i));
        pix.emplace_back(static_cast<int>(i % static_cast<std::size_t>(width)), static_cast<int>(i / static_cast<std::size_t>(width)));
      }
    PointCloud valid = select(c, keep);
    valid.pixels = std::move(pix);
    valid.width = static_cast<int>(width);
    valid.height = static_cast<int>(height);
    return valid;
  }
  for (std::size_t i = 0; i < n; ++i)
    if (!c.positions[i].allFinite())
      throw Error(path, data == "ascii" ? line_at(where[i]) : byte_at(where[i]),
                  fmt::format("point {} has a NaN or infinite coordinate in an unorganized cloud", i));
  c.width = organized_w;
  c.height = organized_h;
  return c;
}

void write_pcd(const std::string& path, const PointCloud& c, const WriteOptions& opt) {
  check_consistent(c, path);
  auto cols = columns_of(c, true);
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
  if (c.width > 0 && c.height > 0) head += fmt::format("# scanpipe_organized {} {}\n", c.width, c.height);
  head += "VERSION 0.7\nFIELDS" + names + "\nSIZE" + sizes + "\nTYPE" + types + "\nCOUNT" + counts + "\n";
  head += fmt::format("WIDTH {}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {}\nDATA {}\n", c.size(), c.size(),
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
