// Decoding plus triangulation of one simulated 1280 x 1024 view against OpenCV's
// structured_light module in the same run: OpenCV's GrayCodePattern (getProjPixel per
// pixel, then the same ray-plane triangulation at the integer column's centre) versus
// scanpipe's Gray code + 4-step phase decoder. Both patterns are rendered by the same rig:
// noise sigma 2 gray levels, textured albedo 0.2-0.9, slight projector defocus.
#include <omp.h>

#include <cmath>
#include <chrono>
#include <cstdio>

#include <opencv2/core.hpp>
#include <opencv2/structured_light.hpp>

#include "bench_common.hpp"
#include "core/memory.hpp"
#include "reconstruct/reconstruct.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"

using namespace scanpipe;

namespace {
struct Score {
  double valid = 0, column_rms = 0, outliers = 0, rms_mm = 0;
};

Score score(const sim::ViewGeometry& g, const std::vector<float>& column, const PointCloud& cloud, int width) {
  std::size_t lit = 0, valid = 0, out = 0, n3 = 0;
  double s2 = 0, s3 = 0;
  std::vector<char> use(g.centre.size(), 0);
  for (std::size_t i = 0; i < g.centre.size(); ++i) {
    const auto& t = g.centre[i];
    use[i] = t.hit && t.lit && t.lambert > 0.2f;
  }
  for (auto e : g.edge_pixel) use[e] = 0;
  for (std::size_t i = 0; i < g.centre.size(); ++i) {
    if (!use[i]) continue;
    ++lit;
    if (std::isnan(column[i])) continue;
    ++valid;
    const double e = column[i] - g.centre[i].projector.x();
    if (std::abs(e) > 1) ++out;
    else s2 += e * e;
  }
  for (std::size_t k = 0; k < cloud.size(); ++k) {
    const std::size_t i = static_cast<std::size_t>(cloud.pixels[k].y()) * static_cast<std::size_t>(width) + static_cast<std::size_t>(cloud.pixels[k].x());
    if (!use[i]) continue;
    const double e2 = (cloud.positions[k] - g.centre[i].point.cast<double>()).squaredNorm();
    if (e2 < 1) {
      s3 += e2;
      ++n3;
    }
  }
  return {static_cast<double>(valid) / static_cast<double>(lit), std::sqrt(s2 / static_cast<double>(valid - out)),
          static_cast<double>(out) / static_cast<double>(valid), std::sqrt(s3 / static_cast<double>(n3))};
}
}  // namespace

int main() {
  scanpipe::keep_freed_memory();  // as the scanpipe command does
  sim::Rig rig;  // 1280 x 1024 camera, 1280 x 800 projector
  rig.camera.fx = rig.camera.fy = 3000;
  rig.projector.fx = rig.projector.fy = 2200;
  rig.projector.camera_from_projector.translation() = Eigen::Vector3d(150, 0, 0);
  rig.projector.camera_from_projector.linear() = Eigen::AngleAxisd(-0.29, Eigen::Vector3d::UnitY()).toRotationMatrix();
  rig.projector.focus_distance = 480;
  rig.projector.defocus = 0.01;
  rig.scene.albedo = 0.55;             // 0.2 .. 0.9 with the texture
  rig.scene.albedo_texture = 0.35 / 0.55;
  rig.noise.read_sigma = 2;
  const sim::Renderer ren(rig, sim::builtin_part());
  sim::ViewGeometry g;
  ren.geometry(0, g);
  const Manifest m = sim::rig_manifest(rig);
  const int W = rig.camera.width, H = rig.camera.height;
  omp_set_num_threads(2);

  // scanpipe: Gray code with inverses + 4-step phase shift, period 16.
  const auto frames = pattern_frames(rig.patterns);
  std::vector<std::vector<std::uint16_t>> ours(frames.size());
  for (std::size_t f = 0; f < frames.size(); ++f) ren.shade(g, frames[f], 0, f, ours[f]);
  // As an 8-bit (Mono8) camera delivers them.
  std::vector<std::vector<std::uint8_t>> ours8(frames.size());
  for (std::size_t f = 0; f < frames.size(); ++f) ours8[f].assign(ours[f].begin(), ours[f].end());
  // One calibration's ray table and one decoder serve view after view, as on the rig:
  // their set-up is timed apart from the per-view work.
  RayTable rays;
  const double t_table = bench::median_seconds(1, [&] { rays = ray_table(m); });
  Decoder dec(rig.patterns, W, H, 8);
  DecodedView d;
  PointCloud c_ours;
  double t_fold = 0, t_finish = 0, t_tri = 0;
  const double t_ours = bench::median_seconds(9, [&] {
    const auto t0 = std::chrono::steady_clock::now();
    dec.restart();
    for (const auto& f : ours8) dec.add(f.data());
    const auto t1 = std::chrono::steady_clock::now();
    dec.finish(d);
    const auto t2 = std::chrono::steady_clock::now();
    triangulate(d, rays, c_ours);
    const auto t3 = std::chrono::steady_clock::now();
    t_fold = std::chrono::duration<double>(t1 - t0).count();
    t_finish = std::chrono::duration<double>(t2 - t1).count();
    t_tri = std::chrono::duration<double>(t3 - t2).count();
  });
  const Score s_ours = score(g, d.column, c_ours, W);
  // One view through a reused decoder, as timed above (without the split).
  auto decode_view = [&](Decoder& decoder, const auto& view_frames, DecodedView& view, PointCloud& cloud) {
    decoder.restart();
    for (const auto& f : view_frames) decoder.add(f.data());
    decoder.finish(view);
    triangulate(view, rays, cloud);
  };
  const double t_ours16 = bench::median_seconds(5, [&] { decode_view(dec, ours, d, c_ours); });
  // The first view of a fresh decoder and cloud (allocation and page faults included).
  const double t_cold = bench::median_seconds(1, [&] {
    Decoder fresh(rig.patterns, W, H, 8);
    for (const auto& f : ours) fresh.add(f.data());
    PointCloud c = triangulate(fresh.finish(), rays);
  });

  // The same frames with the optional local plane fit of the columns.
  DecodeOptions fit_options;
  fit_options.local_fit = true;
  Decoder fit_dec(rig.patterns, W, H, 8, fit_options);
  DecodedView fit_d;
  PointCloud c_fit;
  const double t_fit = bench::median_seconds(5, [&] { decode_view(fit_dec, ours8, fit_d, c_fit); });
  const Score s_fit = score(g, fit_d.column, c_fit, W);

  // scanpipe, heterodyne: 4 steps at periods 16, 18 and 18.25 (beats 144 and 1314), no Gray code.
  sim::Rig het_rig = rig;
  het_rig.patterns.gray_columns = false;
  het_rig.patterns.heterodyne_periods = {18, 18.25};
  const sim::Renderer het_ren(het_rig, sim::builtin_part());
  const auto het_frames = pattern_frames(het_rig.patterns);
  std::vector<std::vector<std::uint8_t>> het(het_frames.size());
  for (std::size_t f = 0; f < het_frames.size(); ++f) {
    const auto img = het_ren.shade(g, het_frames[f], 0, f);
    het[f].assign(img.begin(), img.end());
  }
  Decoder het_dec(het_rig.patterns, W, H, 8);
  DecodedView het_d;
  PointCloud c_het;
  const double t_het = bench::median_seconds(9, [&] { decode_view(het_dec, het, het_d, c_het); });
  const Score s_het = score(g, het_d.column, c_het, W);

  // OpenCV: its Gray code patterns (with inverses) and white/black references.
  auto cvp = cv::structured_light::GrayCodePattern::create(rig.projector.width, rig.projector.height);
  std::vector<cv::Mat> patterns;
  cvp->generate(patterns);
  cv::Mat white(rig.projector.height, rig.projector.width, CV_8U, cv::Scalar(255)), black(rig.projector.height, rig.projector.width, CV_8U, cv::Scalar(0));
  cvp->getImagesForShadowMasks(black, white);
  std::vector<cv::Mat> captured;
  auto render = [&](const cv::Mat& p, std::size_t index) {
    std::vector<std::uint8_t> img(p.begin<std::uint8_t>(), p.end<std::uint8_t>());
    std::vector<std::uint16_t> out;
    ren.shade_image(g, img, p.cols, p.rows, 0, 1000 + index, out);
    cv::Mat m8(H, W, CV_8U);
    for (std::size_t i = 0; i < out.size(); ++i) m8.data[i] = static_cast<std::uint8_t>(out[i]);
    return m8;
  };
  for (std::size_t i = 0; i < patterns.size(); ++i) captured.push_back(render(patterns[i], i));
  const cv::Mat cam_white = render(white, 900), cam_black = render(black, 901);
  DecodedView o;
  o.width = W;
  o.height = H;
  PointCloud c_cv;
  const double t_cv = bench::median_seconds(3, [&] {
    o.column.assign(static_cast<std::size_t>(W) * H, std::numeric_limits<float>::quiet_NaN());
    o.intensity.assign(o.column.size(), 0);
    o.quality.assign(o.column.size(), 0);
    o.reason.assign(o.column.size(), Invalid::None);
#pragma omp parallel for schedule(dynamic, 16)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const std::size_t i = static_cast<std::size_t>(y) * W + x;
        // OpenCV's own shadow mask: white - black above its black threshold.
        if (cam_white.at<std::uint8_t>(y, x) - cam_black.at<std::uint8_t>(y, x) <= 40) {
          o.reason[i] = Invalid::Shadow;
          continue;
        }
        cv::Point p;
        if (!cvp->getProjPixel(captured, x, y, p)) o.column[i] = static_cast<float>(p.x);  // false means "decoded"
        else o.reason[i] = Invalid::Disagree;
      }
    c_cv = triangulate(o, m);
  });
  const Score s_cv = score(g, o.column, c_cv, W);

  std::printf("decode + triangulate one 1280 x 1024 view, 2 threads; sigma 2, albedo 0.2-0.9, defocus\n");
  std::printf("  %-34s %9s %10s %12s %10s %9s\n", "method", "ms", "valid lit", "column RMS", "outliers", "3D RMS");
  std::printf("  %-34s %9.1f %9.2f%% %9.4f px %9.4f%% %6.4f mm\n", "OpenCV GrayCodePattern::getProjPixel", 1e3 * t_cv, 100 * s_cv.valid,
              s_cv.column_rms, 100 * s_cv.outliers, s_cv.rms_mm);
  std::printf("  %-34s %9.1f %9.2f%% %9.4f px %9.4f%% %6.4f mm\n", "scanpipe Gray + 4-step phase", 1e3 * t_ours, 100 * s_ours.valid,
              s_ours.column_rms, 100 * s_ours.outliers, s_ours.rms_mm);
  std::printf("  %-34s %9.1f  (the same frames in 16-bit buffers)\n", "scanpipe, 16-bit input", 1e3 * t_ours16);
  std::printf("  %-34s %9.1f %9.2f%% %9.4f px %9.4f%% %6.4f mm\n", "scanpipe Gray + phase, --local-fit", 1e3 * t_fit, 100 * s_fit.valid,
              s_fit.column_rms, 100 * s_fit.outliers, s_fit.rms_mm);
  std::printf("  %-34s %9.1f %9.2f%% %9.4f px %9.4f%% %6.4f mm\n", "scanpipe heterodyne 16/18/18.25", 1e3 * t_het, 100 * s_het.valid,
              s_het.column_rms, 100 * s_het.outliers, s_het.rms_mm);
  std::printf("  speed: scanpipe %.1fx faster (%zu frames vs OpenCV's %zu + 2)\n", t_cv / t_ours, frames.size(), patterns.size());
  std::printf("  scanpipe per view (last run): folding %zu frames %.1f ms (%.2f ms a frame), finish %.1f ms, triangulation %.1f ms\n",
              frames.size(), 1e3 * t_fold, 1e3 * t_fold / static_cast<double>(frames.size()), 1e3 * t_finish, 1e3 * t_tri);
  std::printf("  once per calibration: ray table %.1f ms; a fresh decoder's first view %.1f ms\n", 1e3 * t_table, 1e3 * t_cold);
  return 0;
}
