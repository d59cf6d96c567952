#include "reconstruct/calibrate.hpp"

#include <filesystem>

#include <fmt/format.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/io_detail.hpp"
#include "reconstruct/reconstruct.hpp"

namespace scanpipe {

CalibrationResult calibrate_recording(const std::string& dir, const CalibrationOptions& o) {
  const Manifest m = read_manifest(dir);
  if (!m.patterns.gray_rows) throw Error(dir, "patterns.gray_rows", "calibration needs projector rows decoded too");
  const cv::Size board(o.corners_x, o.corners_y);
  std::vector<cv::Point3f> object;
  for (int j = 0; j < o.corners_y; ++j)
    for (int i = 0; i < o.corners_x; ++i) object.emplace_back(static_cast<float>(i * o.square), static_cast<float>(j * o.square), 0.0f);
  std::vector<std::vector<cv::Point3f>> objects;
  std::vector<std::vector<cv::Point2f>> cam_pts, proj_pts;
  std::vector<std::size_t> view_of;  // the recording's view of each accepted board
  const double to8 = 255.0 / (std::pow(2.0, m.bit_depth) - 1);
  for (std::size_t v = 0; v < m.views.size(); ++v) {
    std::vector<std::uint16_t> white;
    const DecodedView d = decode_recorded_view(dir, m, v, {}, &white);
    cv::Mat img(m.camera.height, m.camera.width, CV_8U);
    for (std::size_t i = 0; i < white.size(); ++i) img.data[i] = static_cast<std::uint8_t>(std::min(255.0, white[i] * to8));
    std::vector<cv::Point2f> corners;
    if (!cv::findChessboardCorners(img, board, corners, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE)) continue;
    cv::cornerSubPix(img, corners, cv::Size(7, 7), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-3));
    // Moreno & Taubin: a local homography from decoded pairs carries each corner into the projector.
    std::vector<cv::Point2f> proj;
    bool ok = true;
    for (const auto& c : corners) {
      std::vector<cv::Point2f> src, dst;
      for (int y = static_cast<int>(c.y) - o.window; y <= static_cast<int>(c.y) + o.window; ++y)
        for (int x = static_cast<int>(c.x) - o.window; x <= static_cast<int>(c.x) + o.window; ++x) {
          if (x < 0 || y < 0 || x >= d.width || y >= d.height) continue;
          const std::size_t i = static_cast<std::size_t>(y) * d.width + x;
          if (std::isnan(d.column[i]) || std::isnan(d.row[i])) continue;
          src.emplace_back(static_cast<float>(x), static_cast<float>(y));
          dst.emplace_back(d.column[i], d.row[i]);
        }
      if (src.size() < 50) {
        ok = false;
        break;
      }
      const cv::Mat H = cv::findHomography(src, dst, 0);
      if (H.empty()) {
        ok = false;
        break;
      }
      std::vector<cv::Point2f> in{c}, out;
      cv::perspectiveTransform(in, out, H);
      proj.push_back(out[0]);
    }
    if (!ok) continue;
    // The same board pose twice (a repeated capture, two frames naming one file) adds no
    // information and would weigh that pose double: refuse it, naming both views.
    for (std::size_t k = 0; k < cam_pts.size(); ++k) {
      double sum = 0;
      for (std::size_t c = 0; c < corners.size(); ++c) sum += cv::norm(corners[c] - cam_pts[k][c]);
      if (sum / static_cast<double>(corners.size()) < 0.05)
        throw Error(dir, fmt::format("view {}", m.views[v].id),
                    fmt::format("shows the board where view {} did (corners within 0.05 px): a duplicated view; remove one",
                                m.views[view_of[k]].id));
    }
    view_of.push_back(v);
    objects.push_back(object);
    cam_pts.push_back(corners);
    proj_pts.push_back(proj);
  }
  if (objects.size() < 3)
    throw Error(dir, "views", fmt::format("the board was found in {} views; calibration needs at least 3", objects.size()));

  CalibrationResult r;
  r.views = static_cast<int>(objects.size());
  cv::Mat Kc, dc, Kp, dp;
  std::vector<cv::Mat> rv, tv;
  r.camera_rms = cv::calibrateCamera(objects, cam_pts, cv::Size(m.camera.width, m.camera.height), Kc, dc, rv, tv, cv::CALIB_FIX_K3);
  const int pflags = o.projector_distortion ? (cv::CALIB_ZERO_TANGENT_DIST | cv::CALIB_FIX_K3)
                                            : (cv::CALIB_ZERO_TANGENT_DIST | cv::CALIB_FIX_K1 | cv::CALIB_FIX_K2 | cv::CALIB_FIX_K3);
  r.projector_rms = cv::calibrateCamera(objects, proj_pts, cv::Size(m.projector.width, m.projector.height), Kp, dp, rv, tv, pflags);
  cv::Mat R, T, E, F;
  r.stereo_rms = cv::stereoCalibrate(objects, cam_pts, proj_pts, Kc, dc, Kp, dp, cv::Size(m.camera.width, m.camera.height), R, T, E, F,
                                     cv::CALIB_FIX_INTRINSIC);
  Manifest& c = r.calibration;
  c = m;
  c.views.clear();
  c.source = "calibration";
  cv::cv2eigen(Kc, c.camera.K);
  cv::cv2eigen(Kp, c.projector.K);
  for (int i = 0; i < 5; ++i) {
    c.camera.distortion[static_cast<std::size_t>(i)] = i < dc.cols * dc.rows ? dc.at<double>(i) : 0.0;
    c.projector.distortion[static_cast<std::size_t>(i)] = i < dp.cols * dp.rows ? dp.at<double>(i) : 0.0;
  }
  cv::cv2eigen(R, c.R);
  cv::cv2eigen(T, c.T);
  return r;
}

void write_calibration(const std::string& path, const CalibrationResult& r) {
  const Manifest& c = r.calibration;
  cv::Mat Kc, Kp, R, T;
  cv::eigen2cv(c.camera.K, Kc);
  cv::eigen2cv(c.projector.K, Kp);
  cv::eigen2cv(c.R, R);
  cv::eigen2cv(c.T, T);
  const cv::Mat dc(1, 5, CV_64F, const_cast<double*>(c.camera.distortion.data()));
  const cv::Mat dp(1, 5, CV_64F, const_cast<double*>(c.projector.distortion.data()));
  cv::FileStorage fs(".yaml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY);
  fs << "camera_width" << c.camera.width << "camera_height" << c.camera.height << "camera_matrix" << Kc << "camera_distortion" << dc;
  fs << "projector_width" << c.projector.width << "projector_height" << c.projector.height << "projector_matrix" << Kp
     << "projector_distortion" << dp;
  fs << "R" << R << "T" << T;
  fs << "camera_rms" << r.camera_rms << "projector_rms" << r.projector_rms << "stereo_rms" << r.stereo_rms << "views" << r.views;
  const std::string text = fs.releaseAndGetString();
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, text.data(), text.size(), path); });
}

}  // namespace scanpipe
