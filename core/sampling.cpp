#include "core/sampling.hpp"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/random.hpp"

namespace scanpipe {

PointCloud sample_mesh(const Mesh& mesh, const SampleOptions& opt) {
  if (opt.count == 0) throw Error("", "count", "must be positive");
  if (!(opt.noise_sigma >= 0)) throw Error("", "noise", "must be zero or positive");
  if (mesh.triangles.empty()) throw Error("", "mesh", "has no triangles to sample");
  const auto& v = mesh.vertices.positions;
  std::vector<double> cumulative(mesh.triangles.size());
  std::vector<Eigen::Vector3d> face_normal(mesh.triangles.size());
  double total = 0;
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
    const auto& t = mesh.triangles[f];
    const Eigen::Vector3d c = (v[t[1]] - v[t[0]]).cross(v[t[2]] - v[t[0]]);
    const double area = 0.5 * c.norm();
    total += area;
    cumulative[f] = total;
    face_normal[f] = area > 0 ? Eigen::Vector3d(c.normalized()) : Eigen::Vector3d::Zero();
  }
  if (!(total > 0)) throw Error("", "mesh", "has zero surface area");

  PointCloud out;
  out.positions.resize(opt.count);
  out.normals.resize(opt.count);
  ScalarField face{"face_index", ScalarType::Int32, std::vector<double>(opt.count)};
  Random rng(opt.seed);
  Random noise(opt.seed ^ 0xA5A5A5A5DEADBEEFull);  // its own stream: noise leaves the positions drawn alike
  for (std::size_t i = 0; i < opt.count; ++i) {
    // Pick a face with probability proportional to its area, then a uniform point on it.
    const double r = rng.uniform() * total;
    std::size_t f = static_cast<std::size_t>(std::upper_bound(cumulative.begin(), cumulative.end(), r) - cumulative.begin());
    f = std::min(f, cumulative.size() - 1);
    const auto& t = mesh.triangles[f];
    double a = rng.uniform(), b = rng.uniform();
    if (a + b > 1) {
      a = 1 - a;
      b = 1 - b;
    }
    Eigen::Vector3d p = v[t[0]] + a * (v[t[1]] - v[t[0]]) + b * (v[t[2]] - v[t[0]]);
    if (opt.noise_sigma > 0) p += face_normal[f] * (opt.noise_sigma * noise.gaussian());
    out.positions[i] = p;
    out.normals[i] = face_normal[f];
    face.values[i] = static_cast<double>(f);
  }
  out.extras.push_back(std::move(face));
  return out;
}

}  // namespace scanpipe
