#include "core/columns.hpp"

#include <cmath>

#include "core/io_detail.hpp"

namespace scanpipe::detail {

namespace {
bool is_float(ScalarType t) { return t == ScalarType::Float32 || t == ScalarType::Float64; }
bool fits_int32(ScalarType t) { return t != ScalarType::Float32 && t != ScalarType::Float64 && t != ScalarType::UInt32; }

// Component `k` of the first element of an array of small vectors; null when the array
// is empty (no pointer arithmetic on a null pointer: an empty file has no records).
template <typename V>
auto* component(V& v, int k) {
  return v.empty() ? nullptr : v.data()->data() + k;
}

// The type that holds every value of a and b (for x/y/z or nx/ny/nz stored differently).
ScalarType wider(ScalarType a, ScalarType b) { return a == b ? a : ScalarType::Float64; }
}  // namespace

Known known_attribute(std::string_view n, ScalarType t, bool pcd) {
  if (n == "x") return Known::X;
  if (n == "y") return Known::Y;
  if (n == "z") return Known::Z;
  if (is_float(t)) {
    if (n == (pcd ? "normal_x" : "nx")) return Known::NX;
    if (n == (pcd ? "normal_y" : "ny")) return Known::NY;
    if (n == (pcd ? "normal_z" : "nz")) return Known::NZ;
  }
  if (!pcd && t == ScalarType::UInt8) {
    if (n == "red") return Known::Red;
    if (n == "green") return Known::Green;
    if (n == "blue") return Known::Blue;
  }
  if (n == "intensity") return Known::Intensity;
  if (n == "quality") return Known::Quality;
  if (fits_int32(t)) {
    if (n == "pixel_u") return Known::PixelU;
    if (n == "pixel_v") return Known::PixelV;
    if (n == "view_id") return Known::ViewId;
  }
  return Known::None;
}

std::vector<Column> bind_columns(PointCloud& c, std::size_t n, const std::vector<Property>& props, bool pcd,
                                 const std::string& file) {
  std::vector<Known> kinds;
  bool has[static_cast<int>(Known::None)] = {};
  for (const auto& p : props) {
    Known k = known_attribute(p.name, p.type, pcd);
    if (k != Known::None && has[static_cast<int>(k)]) k = Known::None;  // a duplicate name stays an extra
    if (k != Known::None) has[static_cast<int>(k)] = true;
    kinds.push_back(k);
  }
  auto all3 = [&](Known a, Known b, Known d) {
    return has[static_cast<int>(a)] && has[static_cast<int>(b)] && has[static_cast<int>(d)];
  };
  for (const char* axis : {"x", "y", "z"}) {
    Known k = axis[0] == 'x' ? Known::X : axis[0] == 'y' ? Known::Y : Known::Z;
    if (!has[static_cast<int>(k)]) throw Error(file, "header", fmt::format("no vertex property '{}'", axis));
  }
  const bool normals = all3(Known::NX, Known::NY, Known::NZ);
  const bool colors = all3(Known::Red, Known::Green, Known::Blue);
  const bool pixels = has[static_cast<int>(Known::PixelU)] && has[static_cast<int>(Known::PixelV)];
  c.positions.assign(n, Eigen::Vector3d::Zero());
  if (normals) c.normals.assign(n, Eigen::Vector3d::Zero());
  if (colors) c.colors.assign(n, {0, 0, 0});
  if (has[static_cast<int>(Known::Intensity)]) c.intensity.assign(n, 0.0);
  if (has[static_cast<int>(Known::Quality)]) c.quality.assign(n, 0.0);
  if (pixels) c.pixels.assign(n, Eigen::Vector2i::Zero());
  if (has[static_cast<int>(Known::ViewId)]) c.view_ids.assign(n, 0);

  // A half set (nx without nz) is carried as extras rather than dropped.
  for (auto& k : kinds) {
    if (!normals && (k == Known::NX || k == Known::NY || k == Known::NZ)) k = Known::None;
    if (!colors && (k == Known::Red || k == Known::Green || k == Known::Blue)) k = Known::None;
    if (!pixels && (k == Known::PixelU || k == Known::PixelV)) k = Known::None;
  }
  std::size_t extras = 0;
  for (auto k : kinds) extras += k == Known::None;
  c.extras.reserve(c.extras.size() + extras);

  std::vector<Column> cols;
  bool first_pos = true, first_nrm = true;
  for (std::size_t i = 0; i < props.size(); ++i) {
    const auto& p = props[i];
    Column col{p.name, p.type, p.offset, Dest::F64, nullptr, 1};
    switch (kinds[i]) {
      case Known::X:
      case Known::Y:
      case Known::Z: {
        const int axis = static_cast<int>(kinds[i]) - static_cast<int>(Known::X);
        col.data = component(c.positions, axis);
        col.stride = 3;
        c.storage.position = first_pos ? p.type : wider(c.storage.position, p.type);
        first_pos = false;
        break;
      }
      case Known::NX:
      case Known::NY:
      case Known::NZ: {
        const int axis = static_cast<int>(kinds[i]) - static_cast<int>(Known::NX);
        col.data = component(c.normals, axis);
        col.stride = 3;
        c.storage.normal = first_nrm ? p.type : wider(c.storage.normal, p.type);
        first_nrm = false;
        break;
      }
      case Known::Red:
      case Known::Green:
      case Known::Blue:
        col.dest = Dest::U8;
        col.data = component(c.colors, static_cast<int>(kinds[i]) - static_cast<int>(Known::Red));
        col.stride = 3;
        break;
      case Known::Intensity:
        col.data = c.intensity.data();
        c.storage.intensity = p.type;
        break;
      case Known::Quality:
        col.data = c.quality.data();
        c.storage.quality = p.type;
        break;
      case Known::PixelU:
      case Known::PixelV:
        col.dest = Dest::I32;
        col.data = component(c.pixels, kinds[i] == Known::PixelU ? 0 : 1);
        col.stride = 2;
        break;
      case Known::ViewId:
        col.dest = Dest::I32;
        col.data = c.view_ids.data();
        break;
      case Known::None:
        c.extras.push_back(ScalarField{p.name, p.type, std::vector<double>(n, 0.0)});
        col.data = c.extras.back().values.data();
        break;
    }
    cols.push_back(std::move(col));
  }
  return cols;
}

std::vector<Column> columns_of(const PointCloud& c, bool pcd) {
  std::vector<Column> cols;
  auto add = [&](std::string name, ScalarType type, Dest dest, const void* data, std::size_t stride) {
    cols.push_back(Column{std::move(name), type, 0, dest, const_cast<void*>(data), stride});
  };
  const char* xyz[] = {"x", "y", "z"};
  const char* nrm_ply[] = {"nx", "ny", "nz"};
  const char* nrm_pcd[] = {"normal_x", "normal_y", "normal_z"};
  for (int a = 0; a < 3; ++a)
    add(xyz[a], c.storage.position, Dest::F64, component(c.positions, a), 3);
  if (c.has_normals())
    for (int a = 0; a < 3; ++a)
      add(pcd ? nrm_pcd[a] : nrm_ply[a], c.storage.normal, Dest::F64, component(c.normals, a), 3);
  if (!c.colors.empty() && !pcd) {
    const char* rgb[] = {"red", "green", "blue"};
    for (int a = 0; a < 3; ++a) add(rgb[a], ScalarType::UInt8, Dest::U8, component(c.colors, a), 3);
  }
  if (!c.intensity.empty()) add("intensity", c.storage.intensity, Dest::F64, c.intensity.data(), 1);
  if (!c.quality.empty()) add("quality", c.storage.quality, Dest::F64, c.quality.data(), 1);
  if (!c.pixels.empty()) {
    add("pixel_u", ScalarType::Int32, Dest::I32, component(c.pixels, 0), 2);
    add("pixel_v", ScalarType::Int32, Dest::I32, component(c.pixels, 1), 2);
  }
  if (!c.view_ids.empty()) add("view_id", ScalarType::Int32, Dest::I32, c.view_ids.data(), 1);
  for (const auto& e : c.extras) add(e.name, e.type, Dest::F64, e.values.data(), 1);
  std::size_t off = 0;
  for (auto& col : cols) {
    col.offset = off;
    off += scalar_size(col.type);
  }
  return cols;
}

std::size_t record_size(const std::vector<Column>& cols) {
  std::size_t s = 0;
  for (const auto& c : cols) s += scalar_size(c.type);
  return s;
}

namespace {
template <typename Src, typename Dst>
void decode_loop(const char* src, std::size_t rec, std::size_t count, Dst* dst, std::size_t stride, bool swap) {
  if (swap) {
    for (std::size_t i = 0; i < count; ++i) dst[i * stride] = static_cast<Dst>(load_scalar<Src>(src + i * rec, true));
  } else {
    for (std::size_t i = 0; i < count; ++i) {
      Src v;
      std::memcpy(&v, src + i * rec, sizeof(Src));
      dst[i * stride] = static_cast<Dst>(v);
    }
  }
}

template <typename Dst>
void decode_typed(const char* src, std::size_t rec, std::size_t count, ScalarType t, Dst* dst, std::size_t stride,
                  bool swap) {
  switch (t) {
    case ScalarType::Int8: decode_loop<std::int8_t>(src, rec, count, dst, stride, swap); break;
    case ScalarType::UInt8: decode_loop<std::uint8_t>(src, rec, count, dst, stride, swap); break;
    case ScalarType::Int16: decode_loop<std::int16_t>(src, rec, count, dst, stride, swap); break;
    case ScalarType::UInt16: decode_loop<std::uint16_t>(src, rec, count, dst, stride, swap); break;
    case ScalarType::Int32: decode_loop<std::int32_t>(src, rec, count, dst, stride, swap); break;
    case ScalarType::UInt32: decode_loop<std::uint32_t>(src, rec, count, dst, stride, swap); break;
    case ScalarType::Float32: decode_loop<float>(src, rec, count, dst, stride, swap); break;
    case ScalarType::Float64: decode_loop<double>(src, rec, count, dst, stride, swap); break;
  }
}

template <typename Dst, typename Src>
void encode_loop(char* out, std::size_t rec, std::size_t count, const Src* src, std::size_t stride, bool swap) {
  for (std::size_t i = 0; i < count; ++i) {
    Dst v = static_cast<Dst>(src[i * stride]);
    if (swap) {
      char* b = reinterpret_cast<char*>(&v);
      for (std::size_t k = 0; k < sizeof(Dst) / 2; ++k) std::swap(b[k], b[sizeof(Dst) - 1 - k]);
    }
    std::memcpy(out + i * rec, &v, sizeof(Dst));
  }
}

template <typename Src>
void encode_typed(char* out, std::size_t rec, std::size_t count, ScalarType t, const Src* src, std::size_t stride,
                  bool swap) {
  switch (t) {
    case ScalarType::Int8: encode_loop<std::int8_t>(out, rec, count, src, stride, swap); break;
    case ScalarType::UInt8: encode_loop<std::uint8_t>(out, rec, count, src, stride, swap); break;
    case ScalarType::Int16: encode_loop<std::int16_t>(out, rec, count, src, stride, swap); break;
    case ScalarType::UInt16: encode_loop<std::uint16_t>(out, rec, count, src, stride, swap); break;
    case ScalarType::Int32: encode_loop<std::int32_t>(out, rec, count, src, stride, swap); break;
    case ScalarType::UInt32: encode_loop<std::uint32_t>(out, rec, count, src, stride, swap); break;
    case ScalarType::Float32: encode_loop<float>(out, rec, count, src, stride, swap); break;
    case ScalarType::Float64: encode_loop<double>(out, rec, count, src, stride, swap); break;
  }
}
}  // namespace

void decode_records(const char* records, std::size_t rec, std::size_t first, std::size_t count,
                    const std::vector<Column>& cols, bool swap) {
  for (const auto& c : cols) {
    const char* src = records + c.offset;
    switch (c.dest) {
      case Dest::F64:
        decode_typed(src, rec, count, c.type, static_cast<double*>(c.data) + first * c.stride, c.stride, swap);
        break;
      case Dest::U8:
        decode_typed(src, rec, count, c.type, static_cast<std::uint8_t*>(c.data) + first * c.stride, c.stride, swap);
        break;
      case Dest::I32:
        decode_typed(src, rec, count, c.type, static_cast<std::int32_t*>(c.data) + first * c.stride, c.stride, swap);
        break;
    }
  }
}

void encode_records(char* records, std::size_t rec, std::size_t first, std::size_t count,
                    const std::vector<Column>& cols, bool swap) {
  for (const auto& c : cols) {
    char* out = records + c.offset;
    switch (c.dest) {
      case Dest::F64:
        encode_typed(out, rec, count, c.type, static_cast<const double*>(c.data) + first * c.stride, c.stride, swap);
        break;
      case Dest::U8:
        encode_typed(out, rec, count, c.type, static_cast<const std::uint8_t*>(c.data) + first * c.stride, c.stride,
                     swap);
        break;
      case Dest::I32:
        encode_typed(out, rec, count, c.type, static_cast<const std::int32_t*>(c.data) + first * c.stride, c.stride,
                     swap);
        break;
    }
  }
}

void set_value(const Column& c, std::size_t i, double v) {
  switch (c.dest) {
    case Dest::F64: static_cast<double*>(c.data)[i * c.stride] = v; break;
    case Dest::U8: static_cast<std::uint8_t*>(c.data)[i * c.stride] = static_cast<std::uint8_t>(v); break;
    case Dest::I32: static_cast<std::int32_t*>(c.data)[i * c.stride] = static_cast<std::int32_t>(v); break;
  }
}

double get_value(const Column& c, std::size_t i) {
  switch (c.dest) {
    case Dest::F64: return static_cast<const double*>(c.data)[i * c.stride];
    case Dest::U8: return static_cast<const std::uint8_t*>(c.data)[i * c.stride];
    case Dest::I32: return static_cast<const std::int32_t*>(c.data)[i * c.stride];
  }
  return 0;
}

void append_text_record(std::string& out, const std::vector<Column>& cols, std::size_t i) {
  for (std::size_t k = 0; k < cols.size(); ++k) {
    if (k) out += ' ';
    append_number(out, get_value(cols[k], i), cols[k].type);
  }
}


}  // namespace scanpipe::detail
