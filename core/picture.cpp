#include "core/picture.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include <fmt/format.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "core/io_detail.hpp"
#include "core/kdtree.hpp"

namespace scanpipe {

PictureColor picture_color_from_name(const std::string& n) {
  if (n == "shade") return PictureColor::shade;
  if (n == "normal") return PictureColor::normal;
  if (n == "quality") return PictureColor::quality;
  if (n == "view") return PictureColor::view;
  if (n == "error") return PictureColor::error;
  throw Error("", "color", fmt::format("'{}' is none of shade, normal, quality, view, error", n));
}

namespace {

// Blue (0) through cyan, green and yellow to red (1): the usual error scale.
std::array<double, 3> jet(double t) {
  t = std::clamp(t, 0.0, 1.0);
  const auto ramp = [&](double c) { return std::clamp(1.5 - std::abs(4 * t - c), 0.0, 1.0); };
  return {ramp(3), ramp(2), ramp(1)};  // r, g, b
}

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  const auto k = v.begin() + static_cast<std::ptrdiff_t>(q * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), k, v.end());
  return *k;
}

// Centre, thinnest axis facing the normals, tilted 25 degrees about the longest axis.
Eigen::Isometry3d default_camera(const PointCloud& c, int width, int height, double& focal) {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (const auto& p : c.positions) centre += p / static_cast<double>(c.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : c.positions) cov += (p - centre) * (p - centre).transpose() / static_cast<double>(c.size());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
  Eigen::Vector3d z = es.eigenvectors().col(0), longest = es.eigenvectors().col(2);
  Eigen::Vector3d mean_normal = Eigen::Vector3d::Zero();
  for (const auto& n : c.normals) mean_normal += n;
  if (mean_normal.dot(z) > 0) z = -z;  // look against the normals: the side they face
  z = Eigen::AngleAxisd(25 * std::numbers::pi / 180, longest) * z;
  const Eigen::Vector3d x = (longest - longest.dot(z) * z).normalized(), y = z.cross(x);
  double radius = 0;
  for (const auto& p : c.positions) radius = std::max(radius, (p - centre).norm());
  const double distance = 3 * std::max(radius, 1e-9);
  focal = 0.45 * std::min(width, height) * distance / std::max(radius, 1e-9);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = y;
  T.linear().col(2) = z;
  T.translation() = centre - distance * z;
  return T;
}

void check(const PointCloud& c, const PictureOptions& o) {
  if (c.empty()) throw Error("", "cloud", "is empty: nothing to draw");
  if (o.width < 16 || o.height < 16 || o.width > 8192 || o.height > 8192)
    throw Error("", "size", fmt::format("{} x {} is not a picture size (16 to 8192 a side)", o.width, o.height));
  if (o.color == PictureColor::view && c.view_ids.size() != c.size()) throw Error("", "color view", "the cloud has no view ids");
  if (o.color == PictureColor::quality && c.quality.size() != c.size()) throw Error("", "color quality", "the cloud has no quality");
  if (o.color == PictureColor::error && (!o.reference || o.reference->empty())) throw Error("", "color error", "needs a reference cloud");
}

// Each point's colour (0-1 RGB) before shading.
std::vector<std::array<double, 3>> point_colors(const PointCloud& c, const PictureOptions& o, const Eigen::Isometry3d& cam_from_world,
                                                PictureInfo& info) {
  static const std::array<std::array<double, 3>, 10> palette{{{0.90, 0.33, 0.25}, {0.25, 0.55, 0.90}, {0.35, 0.75, 0.35}, {0.95, 0.70, 0.20},
                                                              {0.65, 0.40, 0.85}, {0.20, 0.80, 0.80}, {0.90, 0.45, 0.70}, {0.60, 0.60, 0.25},
                                                              {0.55, 0.35, 0.25}, {0.50, 0.50, 0.55}}};
  std::vector<std::array<double, 3>> col(c.size(), {0.8, 0.8, 0.8});
  if (o.color == PictureColor::normal && c.has_normals())
    for (std::size_t i = 0; i < c.size(); ++i) {
      const Eigen::Vector3d n = cam_from_world.linear() * c.normals[i];
      col[i] = {0.5 + 0.5 * n.x(), 0.5 - 0.5 * n.y(), 0.5 - 0.5 * n.z()};
    }
  if (o.color == PictureColor::view)
    for (std::size_t i = 0; i < c.size(); ++i) col[i] = palette[static_cast<std::size_t>(std::abs(c.view_ids[i])) % palette.size()];
  if (o.color == PictureColor::quality) {
    const double lo = percentile(c.quality, 0.01), hi = percentile(c.quality, 0.99);
    for (std::size_t i = 0; i < c.size(); ++i) col[i] = jet(hi > lo ? (c.quality[i] - lo) / (hi - lo) : 0.5);
  }
  if (o.color == PictureColor::error) {
    const KdTree tree(o.reference->positions);
    std::vector<double> d(c.size());
#pragma omp parallel for schedule(static)
    for (std::size_t i = 0; i < c.size(); ++i) {
      std::uint32_t j = 0;
      double d2 = 0;
      tree.knn(c.positions[i], 1, &j, &d2);
      // To the nearest reference point's tangent plane when it has normals (the surface
      // the kept points stand for, as the paper's error measures), else to the point.
      d[i] = o.reference->has_normals() ? std::abs(o.reference->normals[j].dot(c.positions[i] - o.reference->positions[j])) : std::sqrt(d2);
    }
    info.error_scale = o.error_scale > 0 ? o.error_scale : percentile(d, 0.99);
    for (std::size_t i = 0; i < c.size(); ++i) col[i] = jet(info.error_scale > 0 ? d[i] / info.error_scale : 0);
  }
  return col;
}

}  // namespace

PictureInfo write_picture(const std::string& path, const PointCloud& c, const PictureOptions& o) {
  try {
    check(c, o);
  } catch (const Error& e) {
    throw Error(path, e.where(), e.problem());
  }
  double focal = 0;
  const Eigen::Isometry3d world_from_cam = o.camera ? *o.camera : default_camera(c, o.width, o.height, focal);
  if (o.camera) focal = 0.9 * std::max(o.width, o.height);
  const Eigen::Isometry3d cam_from_world = world_from_cam.inverse();
  PictureInfo info;
  const auto col = point_colors(c, o, cam_from_world, info);
  // Splat side: the median spacing as seen at the median depth, at least a pixel.
  std::vector<double> depth;
  for (std::size_t i = 0; i < c.size(); i += std::max<std::size_t>(1, c.size() / 1000)) depth.push_back((cam_from_world * c.positions[i]).z());
  const double z_med = std::max(1e-9, percentile(depth, 0.5));
  const double spacing = std::sqrt(std::max(1e-18, [&] {
    Eigen::AlignedBox3d box;
    for (const auto& p : c.positions) box.extend(p);
    const Eigen::Vector3d s = box.sizes();
    return (s.x() * s.y() + s.y() * s.z() + s.x() * s.z()) / static_cast<double>(c.size());
  }()));
  const int side = o.splat > 0 ? static_cast<int>(std::lround(o.splat)) : std::clamp(static_cast<int>(std::ceil(1.3 * focal * spacing / z_med)), 1, 9);
  cv::Mat img(o.height, o.width, CV_8UC3, cv::Scalar(255, 255, 255));
  std::vector<float> zbuf(static_cast<std::size_t>(o.width) * o.height, std::numeric_limits<float>::max());
  for (std::size_t i = 0; i < c.size(); ++i) {
    const Eigen::Vector3d p = cam_from_world * c.positions[i];
    if (p.z() <= 0) continue;
    const int u = static_cast<int>(std::lround(focal * p.x() / p.z() + 0.5 * o.width)), v = static_cast<int>(std::lround(focal * p.y() / p.z() + 0.5 * o.height));
    // Lit from the camera: Lambert's cosine between the normal and the line of sight.
    double light = 1;
    if (c.has_normals()) light = 0.25 + 0.75 * std::abs((cam_from_world.linear() * c.normals[i]).dot(p.normalized()));
    const cv::Vec3b bgr(static_cast<std::uint8_t>(255 * col[i][2] * light), static_cast<std::uint8_t>(255 * col[i][1] * light),
                        static_cast<std::uint8_t>(255 * col[i][0] * light));
    bool drawn = false;
    for (int dv = -side / 2; dv <= (side - 1) / 2; ++dv)
      for (int du = -side / 2; du <= (side - 1) / 2; ++du) {
        const int x = u + du, y = v + dv;
        if (x < 0 || y < 0 || x >= o.width || y >= o.height) continue;
        float& z = zbuf[static_cast<std::size_t>(y) * o.width + x];
        if (static_cast<float>(p.z()) >= z) continue;
        z = static_cast<float>(p.z());
        img.at<cv::Vec3b>(y, x) = bgr;
        drawn = true;
      }
    info.points_drawn += drawn;
  }
  std::vector<std::uint8_t> png;
  if (!cv::imencode(".png", img, png)) throw Error(path, "", "the picture could not be encoded as PNG");
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, png.data(), png.size(), path); });
  return info;
}

}  // namespace scanpipe
