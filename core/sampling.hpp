#pragma once
// Area-weighted random sampling of a triangle mesh, with the exact face normal at every
// sample: dense test clouds with known true normals come from real meshes.
#include <cstdint>

#include "core/point_cloud.hpp"

namespace scanpipe {

struct SampleOptions {
  std::size_t count = 100000;
  std::uint64_t seed = 1;
  double noise_sigma = 0.0;  // gaussian displacement along the normal (mesh units)
};

// Positions and unit face normals (from the triangle winding), plus an extra
// "face_index" naming the triangle each sample lies on. Throws Error on an empty or
// zero-area mesh or a non-positive count.
PointCloud sample_mesh(const Mesh& mesh, const SampleOptions& options);

}  // namespace scanpipe
