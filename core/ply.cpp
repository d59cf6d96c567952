// PLY: ascii, binary_little_endian and binary_big_endian; vertex properties in any order
// and of any scalar type; faces as lists; other elements skipped; unknown vertex
// properties kept as extras and written back.
#include <algorithm>
#include <bit>
#include <cmath>
#include <optional>

#include "core/columns.hpp"
#include "core/io.hpp"
#include "core/io_detail.hpp"

namespace scanpipe {
namespace {
using namespace detail;

enum class Encoding { Ascii, BinaryLE, BinaryBE };

std::optional<ScalarType> ply_type(std::string_view s) {
  if (s == "char" || s == "int8") return ScalarType::Int8;
  if (s == "uchar" || s == "uint8") return ScalarType::UInt8;
  if (s == "short" || s == "int16") return ScalarType::Int16;
  if (s == "ushort" || s == "uint16") return ScalarType::UInt16;
  if (s == "int" || s == "int32") return ScalarType::Int32;
  if (s == "uint" || s == "uint32") return ScalarType::UInt32;
  if (s == "float" || s == "float32") return ScalarType::Float32;
  if (s == "double" || s == "float64") return ScalarType::Float64;
  return std::nullopt;
}

struct PlyProperty {
  std::string name;
  ScalarType type;
  bool is_list = false;
  ScalarType count_type = ScalarType::UInt8;
};

struct PlyElement {
  std::string name;
  std::size_t count = 0;
  std::vector<PlyProperty> props;
  bool fixed_size() const {
    for (const auto& p : props)
      if (p.is_list) return false;
    return true;
  }
};

struct PlyHeader {
  Encoding encoding = Encoding::Ascii;
  std::vector<PlyElement> elements;
  std::size_t body_offset = 0;
  std::size_t body_line = 0;  // lines consumed by the header (ascii bodies)
  int width = 0, height = 0;
};

PlyHeader parse_header(std::string_view bytes, const std::string& file) {
  PlyHeader h;
  LineReader lines(bytes.data(), bytes.data() + bytes.size());
  std::string_view line;
  std::vector<std::string_view> tok;
  if (!lines.next(line) || line != "ply") throw Error(file, "line 1", "not a PLY file (no 'ply' magic)");
  bool have_format = false;
  while (true) {
    if (!lines.next(line)) throw Error(file, "header", "ends before 'end_header'");
    const std::size_t ln = lines.line_number();
    split_ws(line, tok);
    if (tok.empty()) continue;
    if (tok[0] == "end_header") break;
    if (tok[0] == "comment" || tok[0] == "obj_info") {
      if (tok.size() == 4 && tok[1] == "scanpipe_organized") {
        h.width = organized_size(tok[2], file, ln, "organized width");
        h.height = organized_size(tok[3], file, ln, "organized height");
      }
      continue;
    }
    if (tok[0] == "format") {
      if (tok.size() != 3) throw Error(file, line_at(ln), "malformed 'format' line");
      if (have_format) throw Error(file, line_at(ln), "a second 'format' line");
      if (tok[1] == "ascii") h.encoding = Encoding::Ascii;
      else if (tok[1] == "binary_little_endian") h.encoding = Encoding::BinaryLE;
      else if (tok[1] == "binary_big_endian") h.encoding = Encoding::BinaryBE;
      else throw Error(file, line_at(ln), fmt::format("unknown PLY format '{}'", tok[1]));
      have_format = true;
    } else if (tok[0] == "element") {
      if (tok.size() != 3) throw Error(file, line_at(ln), "malformed 'element' line");
      const long long n = parse_integer(tok[2], file, ln, "element count");
      if (n < 0) throw Error(file, line_at(ln), "negative element count");
      for (const auto& e : h.elements)
        if (e.name == tok[1]) throw Error(file, line_at(ln), fmt::format("a second '{}' element", tok[1]));
      h.elements.push_back(PlyElement{std::string(tok[1]), static_cast<std::size_t>(n), {}});
    } else if (tok[0] == "property") {
      if (h.elements.empty()) throw Error(file, line_at(ln), "property before any element");
      PlyProperty p;
      if (tok.size() == 5 && tok[1] == "list") {
        auto ct = ply_type(tok[2]);
        auto it = ply_type(tok[3]);
        if (!ct || !it) throw Error(file, line_at(ln), "unknown list property type");
        if (*ct == ScalarType::Float32 || *ct == ScalarType::Float64)
          throw Error(file, line_at(ln), fmt::format("list '{}': the count type must be an integer type, not {}", tok[4], tok[2]));
        p = PlyProperty{std::string(tok[4]), *it, true, *ct};
      } else if (tok.size() == 3) {
        auto t = ply_type(tok[1]);
        if (!t) throw Error(file, line_at(ln), fmt::format("unknown property type '{}'", tok[1]));
        p = PlyProperty{std::string(tok[2]), *t, false, ScalarType::UInt8};
      } else {
        throw Error(file, line_at(ln), "malformed 'property' line");
      }
      for (const auto& q : h.elements.back().props)
        if (q.name == p.name)
          throw Error(file, line_at(ln), fmt::format("property '{}' of element '{}' declared twice", p.name, h.elements.back().name));
      h.elements.back().props.push_back(std::move(p));
    } else {
      throw Error(file, line_at(ln), fmt::format("unknown header keyword '{}'", tok[0]));
    }
  }
  if (!have_format) throw Error(file, "header", "no 'format' line");
  if (h.width > 0 && h.height > 0) {
    std::size_t vertices = 0;
    for (const auto& e : h.elements)
      if (e.name == "vertex") vertices = e.count;
    if (vertices > static_cast<std::size_t>(h.width) * static_cast<std::size_t>(h.height))
      throw Error(file, "header", fmt::format("{} vertices in a {} x {} organized scan", vertices, h.width, h.height));
  }
  h.body_offset = static_cast<std::size_t>(lines.position() - bytes.data());
  h.body_line = lines.line_number();
  return h;
}

const char* face_list_name(const PlyElement& e) {
  for (const auto& p : e.props)
    if (p.is_list && (p.name == "vertex_indices" || p.name == "vertex_index")) return p.name.c_str();
  return nullptr;
}

// Appends a polygon as a triangle fan, validating indices.
void add_polygon(Mesh& m, const std::vector<long long>& idx, std::size_t nverts, const std::string& file,
                 const std::string& where) {
  if (idx.size() < 3) throw Error(file, where, fmt::format("face with {} vertices", idx.size()));
  for (auto i : idx)
    if (i < 0 || static_cast<std::size_t>(i) >= nverts)
      throw Error(file, where, fmt::format("face index {} outside 0..{}", i, nverts ? nverts - 1 : 0));
  for (std::size_t k = 1; k + 1 < idx.size(); ++k)
    m.triangles.push_back({static_cast<std::uint32_t>(idx[0]), static_cast<std::uint32_t>(idx[k]),
                           static_cast<std::uint32_t>(idx[k + 1])});
}

void check_positions(const PointCloud& c, const std::string& file, std::size_t first_line, bool ascii,
                     std::size_t body, std::size_t record) {
  for (std::size_t i = 0; i < c.size(); ++i)
    if (!c.positions[i].allFinite())
      throw Error(file, ascii ? line_at(first_line + i) : byte_at(body + i * record),
                  fmt::format("vertex {} has a NaN or infinite coordinate", i));
}

void read_ascii_body(std::string_view bytes, const PlyHeader& h, Mesh& m, const std::string& file) {
  LineReader lines(bytes.data() + h.body_offset, bytes.data() + bytes.size());
  std::string_view line;
  std::vector<std::string_view> tok;
  std::size_t nverts = 0;
  auto next_record = [&](const char* what, std::size_t i, std::size_t count) {
    do {
      if (!lines.next(line))
        throw Error(file, line_at(h.body_line + lines.line_number() + 1),
                    fmt::format("file ends after {} of {} {} records", i, count, what));
      split_ws(line, tok);
    } while (tok.empty());
    return h.body_line + lines.line_number();
  };
  for (const auto& e : h.elements) {
    if (e.name == "vertex") {
      if (!e.fixed_size()) throw Error(file, "element vertex", "list properties on vertices are not supported");
      std::vector<Property> props;
      for (const auto& p : e.props) props.push_back({p.name, p.type, 0});
      // Each value takes a digit and a separator at least.
      check_record_count(e.count, bytes.size() - h.body_offset, 2 * std::max<std::size_t>(1, props.size()), file,
                         "element vertex", "vertices");
      auto cols = bind_columns(m.vertices, e.count, props, false, file);
      std::size_t first_line = 0;
      for (std::size_t i = 0; i < e.count; ++i) {
        const std::size_t ln = next_record("vertex", i, e.count);
        if (i == 0) first_line = ln;
        if (tok.size() != cols.size())
          throw Error(file, line_at(ln), fmt::format("vertex has {} values, the header declares {}", tok.size(), cols.size()));
        for (std::size_t k = 0; k < cols.size(); ++k) {
          const double v = parse_double(tok[k], file, ln, cols[k].name);
          checked_for_type(v, cols[k].type, file, line_at(ln) + " property " + cols[k].name);
          set_value(cols[k], i, as_stored(v, cols[k].type));
        }
      }
      check_positions(m.vertices, file, first_line, true, 0, 0);
      nverts = e.count;
    } else {
      const char* list = face_list_name(e);
      std::vector<long long> idx;
      for (std::size_t i = 0; i < e.count; ++i) {
        const std::size_t ln = next_record(e.name.c_str(), i, e.count);
        std::size_t t = 0;
        for (const auto& p : e.props) {
          if (t >= tok.size()) throw Error(file, line_at(ln), fmt::format("{} record is short", e.name));
          if (!p.is_list) {
            ++t;
            continue;
          }
          const long long n = parse_integer(tok[t++], file, ln, "list count");
          if (n < 0 || t + static_cast<std::size_t>(n) > tok.size())
            throw Error(file, line_at(ln), fmt::format("list '{}' declares {} entries", p.name, n));
          if (list && p.name == list) {
            idx.clear();
            for (long long k = 0; k < n; ++k) idx.push_back(parse_integer(tok[t + k], file, ln, "vertex index"));
            add_polygon(m, idx, nverts, file, line_at(ln));
          }
          t += static_cast<std::size_t>(n);
        }
        if (t != tok.size()) throw Error(file, line_at(ln), fmt::format("{} record has extra values", e.name));
      }
    }
  }
  while (lines.next(line)) {
    split_ws(line, tok);
    if (!tok.empty())
      throw Error(file, line_at(h.body_line + lines.line_number()),
                  "data continues after the last record the header declares (the element counts are too small)");
  }
}

void read_binary_body(std::string_view bytes, const PlyHeader& h, Mesh& m, const std::string& file) {
  const bool swap = (h.encoding == Encoding::BinaryBE) == (std::endian::native == std::endian::little);
  std::size_t pos = h.body_offset;
  const std::size_t end = bytes.size();
  std::size_t nverts = 0;
  auto need = [&](std::size_t n, const std::string& what) {
    if (pos + n > end)
      throw Error(file, byte_at(pos), fmt::format("truncated binary body: {} needs {} more bytes, {} remain", what, n, end - pos));
  };
  for (const auto& e : h.elements) {
    if (e.name == "vertex") {
      if (!e.fixed_size()) throw Error(file, "element vertex", "list properties on vertices are not supported");
      std::vector<Property> props;
      std::size_t rec = 0;
      for (const auto& p : e.props) {
        props.push_back({p.name, p.type, rec});
        rec += scalar_size(p.type);
      }
      if (rec == 0 || (end - pos) / rec < e.count)
        throw Error(file, byte_at(pos),
                    fmt::format("truncated binary body: {} vertices of {} bytes each do not fit in the {} bytes that remain",
                                e.count, rec, end - pos));
      auto cols = bind_columns(m.vertices, e.count, props, false, file);
      decode_records(bytes.data() + pos, rec, 0, e.count, cols, swap);
      check_positions(m.vertices, file, 0, false, pos, rec);
      pos += e.count * rec;
      nverts = e.count;
      continue;
    }
    const char* list = face_list_name(e);
    if (e.fixed_size()) {  // skip whole
      std::size_t rec = 0;
      for (const auto& p : e.props) rec += scalar_size(p.type);
      if (rec > 0 && (end - pos) / rec < e.count)
        throw Error(file, byte_at(pos), fmt::format("truncated binary body: {} records of element {} ({} bytes each) do not fit in the {} bytes that remain",
                                                    e.count, e.name, rec, end - pos));
      pos += rec * e.count;
      continue;
    }
    std::vector<long long> idx;
    for (std::size_t i = 0; i < e.count; ++i) {
      const std::size_t record_start = pos;
      for (const auto& p : e.props) {
        if (!p.is_list) {
          need(scalar_size(p.type), fmt::format("{} {}", e.name, i));
          pos += scalar_size(p.type);
          continue;
        }
        need(scalar_size(p.count_type), fmt::format("{} {}", e.name, i));
        const double nd = load_as_double(bytes.data() + pos, p.count_type, swap);
        pos += scalar_size(p.count_type);
        const std::size_t sz = scalar_size(p.type);
        // Checked as a count of entries that fit in what remains, so no product can wrap.
        if (!(nd >= 0) || nd != std::floor(nd) || nd > static_cast<double>((end - pos) / sz))
          throw Error(file, byte_at(record_start),
                      fmt::format("{} {}: list '{}' declares {} entries, {} bytes remain", e.name, i, p.name, nd, end - pos));
        const std::size_t n = static_cast<std::size_t>(nd);
        if (list && p.name == list) {
          idx.clear();
          for (std::size_t k = 0; k < n; ++k) {
            const double v = load_as_double(bytes.data() + pos + k * sz, p.type, swap);
            if (!(v >= 0 && v < 4294967296.0) || v != std::floor(v))
              throw Error(file, byte_at(record_start), fmt::format("{} {}: vertex index {} is not a vertex", e.name, i, v));
            idx.push_back(static_cast<long long>(v));
          }
          add_polygon(m, idx, nverts, file, byte_at(record_start));
        }
        pos += n * sz;
      }
    }
  }
  if (pos != end)
    throw Error(file, byte_at(pos), fmt::format("{} bytes follow the last element the header declares", end - pos));
}

}  // namespace

Mesh read_ply(const std::string& path) {
  const auto bytes = read_file_bytes(path);
  return parse_ply(bytes.view(), path);
}

Mesh parse_ply(std::string_view bytes, const std::string& path) {
  const PlyHeader h = parse_header(bytes, path);
  bool has_vertex = false;
  for (const auto& e : h.elements) has_vertex |= e.name == "vertex";
  if (!has_vertex) throw Error(path, "header", "no 'vertex' element");
  Mesh m;
  if (h.encoding == Encoding::Ascii)
    read_ascii_body(bytes, h, m, path);
  else
    read_binary_body(bytes, h, m, path);
  m.vertices.width = h.width;
  m.vertices.height = h.height;
  return m;
}

void write_ply(const std::string& path, const PointCloud& c, Triangles triangles, const WriteOptions& opt) {
  check_consistent(c, path);
  const auto cols = columns_of(c, false);
  const std::size_t rec = record_size(cols);
  std::string head = "ply\n";
  head += !opt.binary ? "format ascii 1.0\n"
          : opt.big_endian ? "format binary_big_endian 1.0\n"
                           : "format binary_little_endian 1.0\n";
  head += "comment written by scanpipe\n";
  head += detail::comment_lines(opt.comments, "comment ");
  if (c.width > 0 && c.height > 0) head += fmt::format("comment scanpipe_organized {} {}\n", c.width, c.height);
  head += fmt::format("element vertex {}\n", c.size());
  for (const auto& col : cols) head += fmt::format("property {} {}\n", ply_type_name(col.type), col.name);
  if (!triangles.empty()) {
    head += fmt::format("element face {}\n", triangles.size());
    head += "property list uchar int vertex_indices\n";
  }
  head += "end_header\n";
  const bool swap = opt.big_endian == (std::endian::native == std::endian::little);

  write_file_atomically(path, [&](std::FILE* f) {
    write_all(f, head.data(), head.size(), path);
    constexpr std::size_t chunk = 1 << 15;
    if (opt.binary) {
      std::vector<char> buf(chunk * rec);
      for (std::size_t first = 0; first < c.size(); first += chunk) {
        const std::size_t n = std::min(chunk, c.size() - first);
        encode_records(buf.data(), rec, first, n, cols, swap);
        write_all(f, buf.data(), n * rec, path);
      }
      std::vector<char> fb;
      fb.reserve(chunk * 13);
      for (std::size_t i = 0; i < triangles.size(); ++i) {
        char r[13];
        r[0] = 3;
        for (int k = 0; k < 3; ++k) store_from_double(r + 1 + 4 * k, triangles[i][k], ScalarType::Int32, swap);
        fb.insert(fb.end(), r, r + 13);
        if (fb.size() >= chunk * 13) {
          write_all(f, fb.data(), fb.size(), path);
          fb.clear();
        }
      }
      write_all(f, fb.data(), fb.size(), path);
    } else {
      std::string out;
      for (std::size_t i = 0; i < c.size(); ++i) {
        append_text_record(out, cols, i);
        out += '\n';
        flush_text(f, out, path);
      }
      for (const auto& t : triangles) fmt::format_to(std::back_inserter(out), "3 {} {} {}\n", t[0], t[1], t[2]);
      write_all(f, out.data(), out.size(), path);
    }
  });
}

}  // namespace scanpipe
