#include "reconstruct/reconstruct.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <numbers>

#include <fmt/format.h>

#include "core/camera_model.hpp"
#include "core/error.hpp"
#include "core/normals.hpp"

namespace scanpipe {

std::size_t DecodedView::valid() const {
  return static_cast<std::size_t>(std::count(reason.begin(), reason.end(), Invalid::None));
}

Decoder::Decoder(const PatternSet& patterns, int width, int height, int bit_depth, const DecodeOptions& o)
    : set_(patterns), w_(width), h_(height), full_(std::pow(2.0, bit_depth) - 1), to8_(255.0 / full_), opt_(o),
      frames_(pattern_frames(patterns)) {
  if (!set_.gray_columns) throw Error("", "patterns.gray_columns", "the decoder needs Gray code columns");
  if (set_.phase_steps == 0) throw Error("", "patterns.phase_steps", "the decoder needs phase shifting (3..12 steps)");
  const std::size_t n = static_cast<std::size_t>(w_) * static_cast<std::size_t>(h_);
  white_.assign(n, 0);
  black_.assign(n, 0);
  prev_.assign(n, 0);
  code_.assign(n, 0);
  sin_.assign(n, 0);
  cos_.assign(n, 0);
  if (set_.gray_rows) {
    code_row_.assign(n, 0);
    sin_row_.assign(n, 0);
    cos_row_.assign(n, 0);
  }
  if (!(o.gamma > 0)) throw Error("", "gamma", "must be positive");
  saturated_.assign(n, 0);
}

void Decoder::add(const std::uint16_t* px) {
  if (next_ >= frames_.size()) throw Error("", "frame", fmt::format("more than the {} frames of the pattern set", frames_.size()));
  const PatternFrame f = frames_[next_++];
  const long n = static_cast<long>(white_.size());
  const std::uint16_t sat = static_cast<std::uint16_t>(full_);
  switch (f.kind) {
    case FrameKind::White: std::copy(px, px + n, white_.begin()); break;
    case FrameKind::Black: std::copy(px, px + n, black_.begin()); break;
    case FrameKind::GrayColumn:
    case FrameKind::GrayRow: {
      auto& code = f.kind == FrameKind::GrayColumn ? code_ : code_row_;
      if (set_.inverse) {
        std::copy(px, px + n, prev_.begin());  // decided when its inverse arrives
      } else {
#pragma omp parallel for schedule(static)
        for (long i = 0; i < n; ++i) {
          const double mid = 0.5 * (white_[i] + black_[i]);
          code[i] = (code[i] << 1) | (px[i] > mid ? 1u : 0u);
        }
      }
      break;
    }
    case FrameKind::GrayColumnInverse:
    case FrameKind::GrayRowInverse: {
      auto& code = f.kind == FrameKind::GrayColumnInverse ? code_ : code_row_;
#pragma omp parallel for schedule(static)
      for (long i = 0; i < n; ++i) code[i] = (code[i] << 1) | (prev_[i] > px[i] ? 1u : 0u);
      break;
    }
    case FrameKind::PhaseColumn:
    case FrameKind::PhaseRow: {
      auto& sn = f.kind == FrameKind::PhaseColumn ? sin_ : sin_row_;
      auto& cs = f.kind == FrameKind::PhaseColumn ? cos_ : cos_row_;
      const double a = 2 * std::numbers::pi * f.index / set_.phase_steps;
      const float s = static_cast<float>(std::sin(a)), c = static_cast<float>(std::cos(a));
      const bool gamma = opt_.gamma != 1.0;
      const double inv_gamma = 1.0 / opt_.gamma;
#pragma omp parallel for schedule(static)
      for (long i = 0; i < n; ++i) {
        float value = static_cast<float>(px[i]);
        if (gamma) {
          // Undo the projector's response between the black and white references, so the
          // fringes are sinusoids again.
          const double range = static_cast<double>(white_[i]) - black_[i];
          if (range > 0) {
            const double t = std::clamp((px[i] - static_cast<double>(black_[i])) / range, 0.0, 1.0);
            value = static_cast<float>(black_[i] + range * std::pow(t, inv_gamma));
          }
        }
        sn[i] += s * value;
        cs[i] += c * value;
        saturated_[i] |= px[i] >= sat;
      }
      break;
    }
  }
}

DecodedView Decoder::finish() const {
  if (!complete()) throw Error("", "frames", fmt::format("{} of {} frames arrived", next_, frames_.size()));
  DecodedView d;
  d.width = w_;
  d.height = h_;
  const std::size_t n = white_.size();
  d.column.assign(n, std::numeric_limits<float>::quiet_NaN());
  d.quality.assign(n, 0);
  d.intensity.resize(n);
  d.reason.assign(n, Invalid::None);
  if (set_.gray_rows) d.row.assign(n, std::numeric_limits<float>::quiet_NaN());
  const double period = set_.phase_period;
  const double N = set_.phase_steps;
  const long nn = static_cast<long>(n);
#pragma omp parallel for schedule(static)
  for (long ii = 0; ii < nn; ++ii) {
    const std::size_t i = static_cast<std::size_t>(ii);
    d.intensity[i] = static_cast<float>(white_[i]);
    const double contrast = (white_[i] - black_[i]) * to8_;
    // I_k = A + B cos(phi - 2 pi k / N): sum I_k sin = N B sin(phi) / 2, likewise cos.
    const double modulation = 2.0 / N * std::hypot(sin_[i], cos_[i]) * to8_;
    d.quality[i] = static_cast<float>(modulation / opt_.noise_sigma);
    if (contrast < opt_.min_contrast) {
      d.reason[i] = Invalid::Shadow;
      continue;
    }
    if (saturated_[i] || white_[i] >= full_) {
      d.reason[i] = Invalid::Saturated;
      continue;
    }
    if (modulation < opt_.min_modulation) {
      d.reason[i] = Invalid::LowModulation;
      continue;
    }
    // The coordinate along one axis: the Gray stripe, refined by the phase when shifted.
    auto coordinate = [&](std::uint32_t code, double sn, double cs, bool phase, int extent) {
      const double stripe = gray_decode(code);  // stripe u covers [u, u+1)
      if (!phase) return stripe + 0.5;
      double phi = std::atan2(sn, cs);
      if (phi < 0) phi += 2 * std::numbers::pi;
      const double frac = phi / (2 * std::numbers::pi) * period;  // position within the fringe
      // The fringe order that puts the phase position nearest the stripe's centre: a Gray
      // code off by one stripe at an edge then costs nothing.
      const double order = std::round((stripe + 0.5 - frac) / period);
      const double x = order * period + frac;
      return std::abs(x - (stripe + 0.5)) > 1.0 || x < 0 || x > extent ? std::numeric_limits<double>::quiet_NaN() : x;
    };
    const double x = coordinate(code_[i], sin_[i], cos_[i], true, set_.width);
    const double y = set_.gray_rows ? coordinate(code_row_[i], sin_row_[i], cos_row_[i], set_.phase_rows, set_.height) : 0.0;
    if (std::isnan(x) || std::isnan(y)) {
      d.reason[i] = Invalid::Disagree;
      continue;
    }
    d.column[i] = static_cast<float>(x - 0.5);  // OpenCV convention: column centres at integers
    if (set_.gray_rows) d.row[i] = static_cast<float>(y - 0.5);
  }
  if (opt_.consistency_check) {
    // Mixed pixels at silhouettes decode to columns unrelated to their neighbours'.
    const std::vector<float> col = d.column;
#pragma omp parallel for schedule(static)
    for (int y = 0; y < h_; ++y)
      for (int x = 0; x < w_; ++x) {
        const std::size_t i = static_cast<std::size_t>(y) * w_ + x;
        if (std::isnan(col[i])) continue;
        int agree = 0;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            if (!dx && !dy) continue;
            const int xx = x + dx, yy = y + dy;
            if (xx < 0 || yy < 0 || xx >= w_ || yy >= h_) continue;
            const float c = col[static_cast<std::size_t>(yy) * w_ + xx];
            agree += !std::isnan(c) && std::abs(c - col[i]) <= opt_.max_neighbour_jump * (1 + std::abs(dx));
          }
        if (agree < 3) {
          d.column[i] = std::numeric_limits<float>::quiet_NaN();
          if (!d.row.empty()) d.row[i] = std::numeric_limits<float>::quiet_NaN();
          d.reason[i] = Invalid::Isolated;
        }
      }
  }
  return d;
}

PointCloud triangulate(const DecodedView& v, const Manifest& m, const TriangulateOptions& o) {
  if (m.camera.width != v.width || m.camera.height != v.height)
    throw Error("", "camera", fmt::format("calibration is {} x {}, the view {} x {}", m.camera.width, m.camera.height, v.width, v.height));
  const double fx = m.projector.K(0, 0), cx = m.projector.K(0, 2);
  const Eigen::Matrix3d Rt = m.R.transpose();
  const Eigen::Vector3d C = -Rt * m.T;  // projector centre in the camera frame
  // Rows in parallel, each into its own buffer, joined in row order (deterministic).
  struct Row {
    std::vector<Eigen::Vector3d> p;
    std::vector<Eigen::Vector2i> px;
    std::vector<double> intensity, quality;
  };
  std::vector<Row> rows(static_cast<std::size_t>(v.height));
#pragma omp parallel for schedule(dynamic, 8)
  for (int y = 0; y < v.height; ++y) {
    Row& out = rows[static_cast<std::size_t>(y)];
    for (int x = 0; x < v.width; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * v.width + x;
      if (std::isnan(v.column[i])) continue;
      const Eigen::Vector3d r = undistort_ray(m.camera, x, y);
      Eigen::Vector3d p;
      if (!v.row.empty()) {
        // Least squares between the two rays: camera t r, projector C + s d (camera frame).
        const Eigen::Vector3d d = Rt * Eigen::Vector3d((v.column[i] - cx) / fx, (v.row[i] - m.projector.K(1, 2)) / m.projector.K(1, 1), 1);
        const double a = r.dot(r), b = r.dot(d), c = d.dot(d), e = r.dot(C), f = d.dot(C);
        const double det = a * c - b * b;
        if (std::abs(det) < 1e-12) continue;
        const double t = (e * c - b * f) / det, s = (b * e - a * f) / det;
        p = 0.5 * (t * r + (C + s * d));
      } else {
        // Column u's plane in the projector frame: fx X - (u - cx) Z = 0; in the camera
        // frame (x_p = R x_c + T): (R^T n) . x_c + n . T = 0; the ray is x_c = t r.
        const Eigen::Vector3d n(fx, 0, -(v.column[i] - cx));
        const double den = (Rt * n).dot(r);
        if (std::abs(den) < 1e-12) continue;
        p = (-n.dot(m.T) / den) * r;
      }
      if (!(p.z() > o.min_depth && p.z() < o.max_depth)) continue;
      out.p.push_back(p);
      out.px.emplace_back(x, y);
      out.intensity.push_back(v.intensity[i]);
      out.quality.push_back(v.quality[i]);
    }
  }
  PointCloud c;
  c.width = v.width;
  c.height = v.height;
  for (auto& r : rows) {
    c.positions.insert(c.positions.end(), r.p.begin(), r.p.end());
    c.pixels.insert(c.pixels.end(), r.px.begin(), r.px.end());
    c.intensity.insert(c.intensity.end(), r.intensity.begin(), r.intensity.end());
    c.quality.insert(c.quality.end(), r.quality.begin(), r.quality.end());
  }
  return c;
}

DecodedView decode_recorded_view(const std::string& recording, const Manifest& m, std::size_t view, const DecodeOptions& o,
                                 std::vector<std::uint16_t>* white) {
  if (view >= m.views.size()) throw Error(recording, "view", fmt::format("{} is not a view of the recording ({} views)", view, m.views.size()));
  Decoder dec(m.patterns, m.camera.width, m.camera.height, m.bit_depth, o);
  const auto& frames = m.views[view].frames;
  for (std::size_t f = 0; f < frames.size(); ++f) {
    int w = 0, h = 0;
    auto px = read_frame((std::filesystem::path(recording) / frames[f].file).string(), w, h);
    if (w != m.camera.width || h != m.camera.height)
      throw Error(frames[f].file, "", fmt::format("{} x {} frame in a {} x {} recording", w, h, m.camera.width, m.camera.height));
    dec.add(px.data());
    if (f == 0 && white) *white = std::move(px);  // the set starts with the white reference
  }
  return dec.finish();
}

PointCloud reconstruct_view(const std::string& recording, std::size_t view, const DecodeOptions& o, const Manifest* calibration) {
  const Manifest m = read_manifest(recording);
  PointCloud c = triangulate(decode_recorded_view(recording, m, view, o), calibration ? *calibration : m);
  if (c.size() >= 3) estimate_normals(c, NormalOptions{});
  return c;
}

}  // namespace scanpipe
