#include "core/point_cloud.hpp"

#include <fmt/format.h>

#include "core/error.hpp"

namespace scanpipe {

std::size_t scalar_size(ScalarType t) {
  switch (t) {
    case ScalarType::Int8:
    case ScalarType::UInt8: return 1;
    case ScalarType::Int16:
    case ScalarType::UInt16: return 2;
    case ScalarType::Int32:
    case ScalarType::UInt32:
    case ScalarType::Float32: return 4;
    case ScalarType::Float64: return 8;
  }
  return 0;
}

const char* ply_type_name(ScalarType t) {
  switch (t) {
    case ScalarType::Int8: return "char";
    case ScalarType::UInt8: return "uchar";
    case ScalarType::Int16: return "short";
    case ScalarType::UInt16: return "ushort";
    case ScalarType::Int32: return "int";
    case ScalarType::UInt32: return "uint";
    case ScalarType::Float32: return "float";
    case ScalarType::Float64: return "double";
  }
  return "?";
}

const ScalarField* PointCloud::extra(const std::string& name) const {
  for (const auto& e : extras)
    if (e.name == name) return &e;
  return nullptr;
}

namespace {
void check_length(std::size_t got, std::size_t n, const char* what, const std::string& source) {
  if (got != 0 && got != n)
    throw Error(source, what, fmt::format("has {} entries for {} points", got, n));
}

template <typename T>
void append_selected(std::vector<T>& out, const std::vector<T>& in, std::span<const std::uint32_t> idx) {
  if (in.empty()) return;
  out.reserve(idx.size());
  for (auto i : idx) out.push_back(in[i]);
}

// Moves in[idx[k]] to in[k] (idx ascending, so no value is read after it is overwritten).
template <typename T>
void compact(std::vector<T>& v, std::span<const std::uint32_t> idx) {
  if (v.empty()) return;
  for (std::size_t k = 0; k < idx.size(); ++k) v[k] = v[idx[k]];
  v.resize(idx.size());
}

template <typename T>
void append_all(std::vector<T>& a, const std::vector<T>& b, std::size_t na, std::size_t nb,
                const char* what) {
  if (a.empty() != b.empty() && (na > 0 && nb > 0))
    throw Error("", what, "present in only one of the clouds being joined");
  a.insert(a.end(), b.begin(), b.end());
}
}  // namespace

void check_consistent(const PointCloud& c, const std::string& source) {
  const std::size_t n = c.size();
  check_length(c.normals.size(), n, "normals", source);
  check_length(c.colors.size(), n, "colors", source);
  check_length(c.intensity.size(), n, "intensity", source);
  check_length(c.quality.size(), n, "quality", source);
  check_length(c.pixels.size(), n, "pixels", source);
  check_length(c.view_ids.size(), n, "view ids", source);
  for (const auto& e : c.extras)
    if (e.values.size() != n)
      throw Error(source, "attribute " + e.name,
                  fmt::format("has {} entries for {} points", e.values.size(), n));
}

std::vector<Eigen::Vector3d> gathered(std::span<const Eigen::Vector3d> values, std::span<const std::uint32_t> indices) {
  std::vector<Eigen::Vector3d> out(indices.size());
  const long n = static_cast<long>(indices.size());
#pragma omp parallel for schedule(static)
  for (long k = 0; k < n; ++k) out[static_cast<std::size_t>(k)] = values[indices[static_cast<std::size_t>(k)]];
  return out;
}

PointCloud select(const PointCloud& c, std::span<const std::uint32_t> idx) {
  PointCloud out;
  out.width = c.width;
  out.height = c.height;
  out.storage = c.storage;
  append_selected(out.positions, c.positions, idx);
  append_selected(out.normals, c.normals, idx);
  append_selected(out.colors, c.colors, idx);
  append_selected(out.intensity, c.intensity, idx);
  append_selected(out.quality, c.quality, idx);
  append_selected(out.pixels, c.pixels, idx);
  append_selected(out.view_ids, c.view_ids, idx);
  for (const auto& e : c.extras) {
    ScalarField f{e.name, e.type, {}};
    append_selected(f.values, e.values, idx);
    out.extras.push_back(std::move(f));
  }
  return out;
}

void keep_selected(PointCloud& c, std::span<const std::uint32_t> idx) {
  for (std::size_t k = 0; k < idx.size(); ++k)
    if (idx[k] >= c.size() || (k > 0 && idx[k] <= idx[k - 1]))
      throw Error("", "indices", fmt::format("must be ascending point indices under {}; index {} is {}", c.size(), k, idx[k]));
  compact(c.positions, idx);
  compact(c.normals, idx);
  compact(c.colors, idx);
  compact(c.intensity, idx);
  compact(c.quality, idx);
  compact(c.pixels, idx);
  compact(c.view_ids, idx);
  for (auto& e : c.extras) compact(e.values, idx);
}

void append(PointCloud& a, const PointCloud& b) {
  const std::size_t na = a.size(), nb = b.size();
  if (na == 0) {
    a = b;
    return;
  }
  append_all(a.positions, b.positions, na, nb, "positions");
  append_all(a.normals, b.normals, na, nb, "normals");
  append_all(a.colors, b.colors, na, nb, "colors");
  append_all(a.intensity, b.intensity, na, nb, "intensity");
  append_all(a.quality, b.quality, na, nb, "quality");
  append_all(a.pixels, b.pixels, na, nb, "pixels");
  append_all(a.view_ids, b.view_ids, na, nb, "view ids");
  if (a.extras.size() != b.extras.size())
    throw Error("", "extra attributes", "the clouds being joined carry different attributes");
  for (std::size_t i = 0; i < a.extras.size(); ++i) {
    if (a.extras[i].name != b.extras[i].name)
      throw Error("", "attribute " + a.extras[i].name, "missing from the cloud being joined");
    a.extras[i].values.insert(a.extras[i].values.end(), b.extras[i].values.begin(),
                              b.extras[i].values.end());
  }
  // A merged cloud is no longer one camera image.
  a.width = a.height = 0;
}

BoundingBox bounding_box(std::span<const Eigen::Vector3d> pts) {
  BoundingBox box;
  if (pts.empty()) return box;
  box.min = box.max = pts[0];
  for (const auto& p : pts) {
    box.min = box.min.cwiseMin(p);
    box.max = box.max.cwiseMax(p);
  }
  return box;
}

void check_coordinates(std::span<const Eigen::Vector3d> pts, const std::string& source) {
  constexpr double limit = 1e150;
  for (std::size_t i = 0; i < pts.size(); ++i)
    if (!(pts[i].cwiseAbs().maxCoeff() <= limit))
      throw Error(source, fmt::format("point {}", i),
                  fmt::format("coordinate {:g} is beyond +-1e150 (distances between such points overflow double precision); "
                              "rescale the cloud", pts[i].cwiseAbs().maxCoeff()));
}

void check_grid_cells(const BoundingBox& box, double side, const std::string& what) {
  if (!(side > 0) || !std::isfinite(side)) throw Error("", what, fmt::format("must be a positive length, got {:g}", side));
  const double cells = ((box.max - box.min) / side).maxCoeff();
  if (!(cells < (1 << 21) - 2))
    throw Error("", what, fmt::format("{:g} is too small for the cloud's extent {:g}: over 2^21 cells an axis",
                                      side, (box.max - box.min).maxCoeff()));
}

Eigen::Array3i grid_cell(const Eigen::Vector3d& p, const Eigen::Vector3d& origin, double side) {
  return ((p - origin) / side).array().floor().cast<int>();
}

std::uint64_t cell_key(const Eigen::Array3i& c) {
  return (static_cast<std::uint64_t>(c.x()) << 42) | (static_cast<std::uint64_t>(c.y()) << 21) | static_cast<std::uint64_t>(c.z());
}

}  // namespace scanpipe
