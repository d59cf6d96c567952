// XYZ (x y z, optionally nx ny nz, one point a line) and OFF meshes (polygons are split
// into triangle fans). Both are text; '#' starts a comment.
#include <array>
#include <cmath>

#include "core/io.hpp"
#include "core/io_detail.hpp"

namespace scanpipe {
namespace {
using namespace detail;

std::string_view strip_comment(std::string_view line) {
  const auto h = line.find('#');
  return h == std::string_view::npos ? line : line.substr(0, h);
}

// Shortest round-trip text for a vector stored as `type`.
void append_vec(std::string& out, const Eigen::Vector3d& v, ScalarType type) {
  for (int k = 0; k < 3; ++k) {
    if (k) out += ' ';
    append_number(out, v[k], type);
  }
}
}  // namespace

PointCloud read_xyz(const std::string& path, XyzLayout layout) {
  const auto bytes = read_file_bytes(path);
  return parse_xyz(bytes.view(), path, layout);
}

PointCloud parse_xyz(std::string_view bytes, const std::string& path, XyzLayout layout) {
  LineReader lines(bytes.data(), bytes.data() + bytes.size());
  std::string_view line;
  std::vector<std::string_view> tok;
  PointCloud c;
  std::size_t columns = layout == XyzLayout::Auto ? 0 : 6;
  long long declared = -1;  // some tools write the point count on the first line
  std::size_t declared_line = 0;
  c.storage.position = c.storage.normal = ScalarType::Float64;
  const char* names[] = {"x", "y", "z", layout == XyzLayout::Colors ? "r" : "nx", layout == XyzLayout::Colors ? "g" : "ny",
                         layout == XyzLayout::Colors ? "b" : "nz"};
  while (lines.next(line)) {
    split_ws(strip_comment(line), tok);
    if (tok.empty()) continue;
    const std::size_t ln = lines.line_number();
    if (c.empty() && declared < 0 && tok.size() == 1) {
      declared = parse_integer(tok[0], path, ln, "point count");
      if (declared < 0) throw Error(path, line_at(ln), fmt::format("point count {} is negative", declared));
      declared_line = ln;
      continue;
    }
    if (columns == 0) {
      if (tok.size() != 3 && tok.size() != 6)
        throw Error(path, line_at(ln), fmt::format("expected 3 (x y z) or 6 (x y z nx ny nz) values, found {}", tok.size()));
      columns = tok.size();
    } else if (tok.size() != columns) {
      throw Error(path, line_at(ln),
                  layout == XyzLayout::Auto ? fmt::format("expected {} values like the first point, found {}", columns, tok.size())
                                            : fmt::format("expected 6 values ({}), found {}",
                                                          layout == XyzLayout::Colors ? "x y z r g b" : "x y z nx ny nz", tok.size()));
    }
    Eigen::Vector3d p, n;
    for (int k = 0; k < 3; ++k) p[k] = parse_double(tok[k], path, ln, names[k]);
    if (!p.allFinite()) throw Error(path, line_at(ln), "NaN or infinite coordinate");
    c.positions.push_back(p);
    if (columns == 6) {
      for (int k = 0; k < 3; ++k) n[k] = parse_double(tok[3 + k], path, ln, names[3 + k]);
      if (layout == XyzLayout::Colors) {
        std::array<std::uint8_t, 3> rgb{};
        for (int k = 0; k < 3; ++k) {
          if (!(n[k] >= 0 && n[k] <= 1))
            throw Error(path, line_at(ln), fmt::format("colour {} = {} is outside 0..1", names[3 + k], tok[3 + k]));
          rgb[static_cast<std::size_t>(k)] = static_cast<std::uint8_t>(std::lround(n[k] * 255));
        }
        c.colors.push_back(rgb);
      } else {
        if (!n.allFinite()) throw Error(path, line_at(ln), "NaN or infinite normal");
        c.normals.push_back(n);
      }
    }
  }
  if (declared >= 0 && static_cast<std::size_t>(declared) != c.size())
    throw Error(path, line_at(declared_line), fmt::format("the first line declares {} points, the file holds {}", declared, c.size()));
  if (c.empty()) throw Error(path, "", "no points");
  return c;
}

void write_xyz(const std::string& path, const PointCloud& c, XyzLayout layout) {
  check_consistent(c, path);
  if (layout == XyzLayout::Normals && !c.has_normals()) throw Error(path, "", "an .xyzn file holds normals and the cloud has none");
  if (layout == XyzLayout::Colors && c.colors.empty()) throw Error(path, "", "an .xyzrgb file holds colours and the cloud has none");
  write_file_atomically(path, [&](std::FILE* f) {
    std::string out;
    for (std::size_t i = 0; i < c.size(); ++i) {
      append_vec(out, c.positions[i], c.storage.position);
      if (layout == XyzLayout::Colors) {
        for (int k = 0; k < 3; ++k) fmt::format_to(std::back_inserter(out), " {}", c.colors[i][static_cast<std::size_t>(k)] / 255.0);
      } else if (c.has_normals()) {
        out += ' ';
        append_vec(out, c.normals[i], c.storage.normal);
      }
      out += '\n';
      flush_text(f, out, path);
    }
    write_all(f, out.data(), out.size(), path);
  });
}

Mesh read_off(const std::string& path) {
  const auto bytes = read_file_bytes(path);
  return parse_off(bytes.view(), path);
}

Mesh parse_off(std::string_view bytes, const std::string& path) {
  LineReader lines(bytes.data(), bytes.data() + bytes.size());
  std::string_view line;
  std::vector<std::string_view> tok;
  auto next_tokens = [&](const char* what) {
    while (true) {
      if (!lines.next(line)) throw Error(path, line_at(lines.line_number() + 1), fmt::format("file ends before {}", what));
      split_ws(strip_comment(line), tok);
      if (!tok.empty()) return lines.line_number();
    }
  };
  std::size_t ln = next_tokens("the OFF header");
  // The keyword's prefixes, in the order the format gives them: C (vertex colours), N (normals).
  const std::string_view head = tok[0];
  const bool colors = head == "COFF" || head == "CNOFF";
  const bool normals = head == "NOFF" || head == "CNOFF";
  if (head != "OFF" && !colors && !normals)
    throw Error(path, line_at(ln), fmt::format("not an OFF file (header '{}'; OFF, NOFF, COFF or CNOFF)", head));
  tok.erase(tok.begin());
  if (tok.empty()) ln = next_tokens("the counts line");
  if (tok.size() < 2 || tok.size() > 3) throw Error(path, line_at(ln), "counts line needs vertex and face counts (and edges)");
  const long long nv = parse_integer(tok[0], path, ln, "vertex count");
  const long long nf = parse_integer(tok[1], path, ln, "face count");
  if (nv < 0 || nf < 0) throw Error(path, line_at(ln), "negative count");
  if (nv > 4294967295LL) throw Error(path, line_at(ln), fmt::format("{} vertices: more than 32-bit indices reach", nv));
  const std::size_t rest = bytes.size() - static_cast<std::size_t>(lines.position() - bytes.data());
  check_record_count(static_cast<std::size_t>(nv), rest, 6, path, line_at(ln), "vertices");  // "0 0 0\n"
  check_record_count(static_cast<std::size_t>(nf), rest, 8, path, line_at(ln), "faces");     // "3 0 1 2\n"
  const std::size_t per_vertex = 3 + (normals ? 3 : 0);
  Mesh m;
  m.vertices.storage.position = m.vertices.storage.normal = ScalarType::Float64;
  m.vertices.positions.reserve(static_cast<std::size_t>(nv));
  for (long long i = 0; i < nv; ++i) {
    ln = next_tokens("all vertices are read");
    const bool fits = colors ? (tok.size() == per_vertex + 3 || tok.size() == per_vertex + 4) : tok.size() == per_vertex;
    if (!fits)
      throw Error(path, line_at(ln), fmt::format("vertex {} has {} values; {} vertices have {}", i, tok.size(), head,
                                                 colors ? fmt::format("{} or {}", per_vertex + 3, per_vertex + 4) : std::to_string(per_vertex)));
    Eigen::Vector3d p;
    for (int k = 0; k < 3; ++k) p[k] = parse_double(tok[k], path, ln, "coordinate");
    if (!p.allFinite()) throw Error(path, line_at(ln), "NaN or infinite coordinate");
    m.vertices.positions.push_back(p);
    if (normals) {
      Eigen::Vector3d n;
      for (int k = 0; k < 3; ++k) n[k] = parse_double(tok[3 + k], path, ln, "normal");
      if (!n.allFinite()) throw Error(path, line_at(ln), "NaN or infinite normal");
      m.vertices.normals.push_back(n);
    }
    if (colors) {
      // Integers 0..255, or reals 0..1 (the format allows both; a '.' tells them apart).
      std::array<std::uint8_t, 3> rgb{};
      bool real = false;
      for (std::size_t k = per_vertex; k < tok.size(); ++k) real |= tok[k].find_first_of(".eE") != std::string_view::npos;
      for (int k = 0; k < 3; ++k) {
        const double v = parse_double(tok[per_vertex + static_cast<std::size_t>(k)], path, ln, "colour");
        const double top = real ? 1.0 : 255.0;
        if (!(v >= 0 && v <= top)) throw Error(path, line_at(ln), fmt::format("colour {} is outside 0..{}", v, top));
        rgb[static_cast<std::size_t>(k)] = static_cast<std::uint8_t>(std::lround(real ? v * 255 : v));
      }
      m.vertices.colors.push_back(rgb);
    }
  }
  for (long long f = 0; f < nf; ++f) {
    ln = next_tokens("all faces are read");
    const long long k = parse_integer(tok[0], path, ln, "face size");
    if (k < 3 || static_cast<std::size_t>(k) + 1 > tok.size())
      throw Error(path, line_at(ln), fmt::format("face {} declares {} vertices", f, k));
    std::uint32_t idx[3];
    for (long long j = 0; j < k; ++j) {
      const long long v = parse_integer(tok[static_cast<std::size_t>(j) + 1], path, ln, "vertex index");
      if (v < 0 || v >= nv) throw Error(path, line_at(ln), fmt::format("vertex index {} outside 0..{}", v, nv - 1));
      if (j < 2) {
        idx[j] = static_cast<std::uint32_t>(v);
        continue;
      }
      idx[2] = static_cast<std::uint32_t>(v);
      m.triangles.push_back({idx[0], idx[1], idx[2]});
      idx[1] = idx[2];  // fan around the first vertex
    }
    // What follows the indices is a face colour (3 or 4 numbers), or nothing.
    const std::size_t extra = tok.size() - static_cast<std::size_t>(k) - 1;
    if (extra != 0 && extra != 3 && extra != 4)
      throw Error(path, line_at(ln), fmt::format("face {} has {} values after its indices (a colour has 3 or 4)", f, extra));
    for (std::size_t j = static_cast<std::size_t>(k) + 1; j < tok.size(); ++j) parse_double(tok[j], path, ln, "face colour");
  }
  while (lines.next(line)) {
    split_ws(strip_comment(line), tok);
    if (!tok.empty())
      throw Error(path, line_at(lines.line_number()), fmt::format("data continues after the {} vertices and {} faces the counts line declares", nv, nf));
  }
  return m;
}

void write_off(const std::string& path, const PointCloud& vertices, Triangles triangles) {
  write_file_atomically(path, [&](std::FILE* f) {
    std::string out = fmt::format("OFF\n{} {} 0\n", vertices.size(), triangles.size());
    for (const auto& p : vertices.positions) {
      append_vec(out, p, vertices.storage.position);
      out += '\n';
    }
    for (const auto& t : triangles) fmt::format_to(std::back_inserter(out), "3 {} {} {}\n", t[0], t[1], t[2]);
    write_all(f, out.data(), out.size(), path);
  });
}

}  // namespace scanpipe
