// XYZ (x y z, optionally nx ny nz, one point a line) and OFF meshes (polygons are split
// into triangle fans). Both are text; '#' starts a comment.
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

PointCloud read_xyz(const std::string& path) {
  const auto bytes = read_file_bytes(path);
  LineReader lines(bytes.data(), bytes.data() + bytes.size());
  std::string_view line;
  std::vector<std::string_view> tok;
  PointCloud c;
  std::size_t columns = 0;
  c.storage.position = c.storage.normal = ScalarType::Float64;
  while (lines.next(line)) {
    split_ws(strip_comment(line), tok);
    if (tok.empty()) continue;
    const std::size_t ln = lines.line_number();
    if (columns == 0) {
      if (tok.size() == 1 && c.empty()) continue;  // some tools write the point count first
      if (tok.size() != 3 && tok.size() != 6)
        throw Error(path, line_at(ln), fmt::format("expected 3 (x y z) or 6 (x y z nx ny nz) values, found {}", tok.size()));
      columns = tok.size();
    } else if (tok.size() != columns) {
      throw Error(path, line_at(ln), fmt::format("expected {} values like the first point, found {}", columns, tok.size()));
    }
    Eigen::Vector3d p, n;
    const char* names[] = {"x", "y", "z", "nx", "ny", "nz"};
    for (int k = 0; k < 3; ++k) p[k] = parse_double(tok[k], path, ln, names[k]);
    if (!p.allFinite()) throw Error(path, line_at(ln), "NaN or infinite coordinate");
    c.positions.push_back(p);
    if (columns == 6) {
      for (int k = 0; k < 3; ++k) n[k] = parse_double(tok[3 + k], path, ln, names[3 + k]);
      c.normals.push_back(n);
    }
  }
  if (c.empty()) throw Error(path, "", "no points");
  return c;
}

void write_xyz(const std::string& path, const PointCloud& c) {
  check_consistent(c, path);
  write_file_atomically(path, [&](std::FILE* f) {
    std::string out;
    for (std::size_t i = 0; i < c.size(); ++i) {
      append_vec(out, c.positions[i], c.storage.position);
      if (c.has_normals()) {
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
  if (tok[0] != "OFF") throw Error(path, line_at(ln), fmt::format("not an OFF file (header '{}')", tok[0]));
  tok.erase(tok.begin());
  if (tok.empty()) ln = next_tokens("the counts line");
  if (tok.size() < 2) throw Error(path, line_at(ln), "counts line needs vertex and face counts");
  const long long nv = parse_integer(tok[0], path, ln, "vertex count");
  const long long nf = parse_integer(tok[1], path, ln, "face count");
  if (nv < 0 || nf < 0) throw Error(path, line_at(ln), "negative count");
  Mesh m;
  m.vertices.storage.position = ScalarType::Float64;
  m.vertices.positions.reserve(static_cast<std::size_t>(nv));
  for (long long i = 0; i < nv; ++i) {
    ln = next_tokens("all vertices are read");
    if (tok.size() < 3) throw Error(path, line_at(ln), fmt::format("vertex {} has {} values, needs 3", i, tok.size()));
    Eigen::Vector3d p;
    for (int k = 0; k < 3; ++k) p[k] = parse_double(tok[k], path, ln, "coordinate");
    if (!p.allFinite()) throw Error(path, line_at(ln), "NaN or infinite coordinate");
    m.vertices.positions.push_back(p);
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
