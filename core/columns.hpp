#pragma once
// Columns: the scalar attributes of a PointCloud addressed as strided arrays, shared by
// the PLY and PCD readers and writers. Binary bodies are converted one column at a time
// with the type switch outside the loop, which keeps I/O near memory speed.
#include <string>
#include <string_view>
#include <vector>

#include "core/point_cloud.hpp"

namespace scanpipe::detail {

enum class Dest : std::uint8_t { F64, U8, I32 };

struct Column {
  std::string name;     // property name in the file
  ScalarType type;      // its type in the file
  std::size_t offset;   // byte offset within a binary record
  Dest dest;            // element type in the cloud
  void* data;           // first element in the cloud
  std::size_t stride;   // elements of `dest` between consecutive points
};

// The canonical file names of the known attributes, as PLY writes them. PCD uses
// normal_x/normal_y/normal_z and a packed rgb; both read back to the same attributes.
enum class Known : std::uint8_t { X, Y, Z, NX, NY, NZ, Red, Green, Blue, Intensity, Quality, PixelU, PixelV, ViewId, None };

// Which attribute a file property fills, given the names the format uses for normals.
Known known_attribute(std::string_view name, ScalarType type, bool pcd_names);

// Binds file properties to a cloud of `n` points: resizes the attribute arrays the
// properties name and returns one Column per property (unknown ones become extras).
// Throws Error(file, ...) when x, y or z is missing.
struct Property {
  std::string name;
  ScalarType type;
  std::size_t offset;
};
std::vector<Column> bind_columns(PointCloud& cloud, std::size_t n, const std::vector<Property>& props,
                                 bool pcd_names, const std::string& file);

// The columns a writer emits for `cloud`, in file order, with offsets in a packed record.
// pcd_names: normal_x.. instead of nx.., and no red/green/blue (PCD packs rgb itself).
std::vector<Column> columns_of(const PointCloud& cloud, bool pcd_names);
std::size_t record_size(const std::vector<Column>& cols);

// Column-wise conversion of `count` binary records starting at record `first`.
void decode_records(const char* records, std::size_t record_bytes, std::size_t first, std::size_t count,
                    const std::vector<Column>& cols, bool swap);
void encode_records(char* records, std::size_t record_bytes, std::size_t first, std::size_t count,
                    const std::vector<Column>& cols, bool swap);

// Point i's values as one text line's fields, space-separated (no newline).
void append_text_record(std::string& out, const std::vector<Column>& cols, std::size_t i);

// One value in or out of a column (text formats).
void set_value(const Column& c, std::size_t i, double v);
double get_value(const Column& c, std::size_t i);


}  // namespace scanpipe::detail
