#include "reconstruct/calibrate.hpp"

#include <cmath>
#include <filesystem>
#include <numbers>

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
  if (c.turntable.known()) {
    cv::Mat point, direction;
    cv::eigen2cv(c.turntable.point, point);
    cv::eigen2cv(c.turntable.direction, direction);
    fs << "turntable_axis_point" << point << "turntable_axis_direction" << direction;
  }
  fs << "camera_rms" << r.camera_rms << "projector_rms" << r.projector_rms << "stereo_rms" << r.stereo_rms << "views" << r.views;
  const std::string text = fs.releaseAndGetString();
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, text.data(), text.size(), path); });
}

CalibrationResult read_calibration_result(const std::string& path) {
  CalibrationResult r;
  read_calibration(path, r.calibration);
  const cv::FileStorage fs(path, cv::FileStorage::READ);
  const auto number = [&](const char* key) { return fs[key].empty() ? 0.0 : static_cast<double>(fs[key]); };
  r.camera_rms = number("camera_rms");
  r.projector_rms = number("projector_rms");
  r.stereo_rms = number("stereo_rms");
  r.views = static_cast<int>(number("views"));
  return r;
}

namespace {

// camera_from_board of every view whose board is found, with its recorded angle.
void board_poses(const std::string& dir, const Manifest& m, const Manifest& calib, const CalibrationOptions& o,
                 std::vector<Eigen::Isometry3d>& poses, std::vector<double>& angles, std::vector<Eigen::Vector3d>& centres) {
  const cv::Size board(o.corners_x, o.corners_y);
  std::vector<cv::Point3f> object;
  for (int j = 0; j < o.corners_y; ++j)
    for (int i = 0; i < o.corners_x; ++i) object.emplace_back(static_cast<float>(i * o.square), static_cast<float>(j * o.square), 0.0f);
  cv::Mat K, dist(1, 5, CV_64F);
  cv::eigen2cv(calib.camera.K, K);
  for (int i = 0; i < 5; ++i) dist.at<double>(i) = calib.camera.distortion[static_cast<std::size_t>(i)];
  const double to8 = 255.0 / (std::pow(2.0, m.bit_depth) - 1);
  for (std::size_t v = 0; v < m.views.size(); ++v) {
    std::vector<std::uint16_t> white;
    decode_recorded_view(dir, m, v, {}, &white);
    cv::Mat img(m.camera.height, m.camera.width, CV_8U);
    for (std::size_t i = 0; i < white.size(); ++i) img.data[i] = static_cast<std::uint8_t>(std::min(255.0, white[i] * to8));
    std::vector<cv::Point2f> corners;
    if (!cv::findChessboardCorners(img, board, corners, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE)) continue;
    cv::cornerSubPix(img, corners, cv::Size(7, 7), cv::Size(-1, -1), cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-3));
    cv::Mat rvec, tvec, R;
    cv::solvePnP(object, corners, K, dist, rvec, tvec, false, cv::SOLVEPNP_ITERATIVE);
    cv::Rodrigues(rvec, R);
    Eigen::Matrix3d Re;
    Eigen::Vector3d te;
    cv::cv2eigen(R, Re);
    cv::cv2eigen(tvec, te);
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Re;
    T.translation() = te;
    poses.push_back(T);
    angles.push_back(m.views[v].turntable_deg);
    centres.push_back(T * Eigen::Vector3d(0.5 * (o.corners_x - 1) * o.square, 0.5 * (o.corners_y - 1) * o.square, 0));
  }
}

}  // namespace

TurntableCalibration calibrate_turntable(const std::string& dir, const Manifest& calib, const CalibrationOptions& o) {
  const Manifest m = read_manifest(dir);
  if (m.camera.width != calib.camera.width || m.camera.height != calib.camera.height)
    throw Error(dir, "camera", fmt::format("{}x{} frames, but the calibration is of a {}x{} camera", m.camera.width, m.camera.height,
                                           calib.camera.width, calib.camera.height));
  std::vector<Eigen::Isometry3d> poses;
  std::vector<double> angles;
  std::vector<Eigen::Vector3d> centres;
  board_poses(dir, m, calib, o, poses, angles, centres);
  if (poses.size() < 3) throw Error(dir, "views", fmt::format("the board was found in {} views; the axis needs at least 3", poses.size()));
  // Motions between every two board views: M = C_j C_i^-1, a turn by angle_j - angle_i
  // (all pairs, not only from the first: the widest turns fix the direction best).
  TurntableCalibration r;
  r.views = static_cast<int>(poses.size());
  Eigen::Vector3d direction = Eigen::Vector3d::Zero();
  std::vector<Eigen::Isometry3d> motion;
  for (std::size_t i = 0; i < poses.size(); ++i)
    for (std::size_t j = i + 1; j < poses.size(); ++j) {
      const double recorded = angles[j] - angles[i];
      if (std::abs(recorded) < 1)
        throw Error(dir, fmt::format("views {} and {}", i, j), "turned less than 1 degree apart: no axis from them");
      motion.push_back(poses[j] * poses[i].inverse());
      const Eigen::AngleAxisd aa(motion.back().linear());
      // Oriented by the recorded angle's sign, weighted by how much the turn says (sin).
      direction += (recorded > 0 ? 1.0 : -1.0) * std::sin(aa.angle()) * aa.axis();
    }
  direction.normalize();
  // (I - R) c = t for every motion, plus c on the plane through the board's first
  // centre normal to the axis (the equations leave c free along the axis).
  Eigen::MatrixXd A(3 * motion.size() + 1, 3);
  Eigen::VectorXd b(3 * motion.size() + 1);
  for (std::size_t k = 0; k < motion.size(); ++k) {
    A.block<3, 3>(static_cast<Eigen::Index>(3 * k), 0) = Eigen::Matrix3d::Identity() - motion[k].linear();
    b.segment<3>(static_cast<Eigen::Index>(3 * k)) = motion[k].translation();
  }
  A.row(A.rows() - 1) = direction.transpose();
  b(b.rows() - 1) = direction.dot(centres[0]);
  const Eigen::Vector3d point = A.colPivHouseholderQr().solve(b);
  r.axis = {point, direction};
  double angle2 = 0, residual2 = 0, spread2 = 0;
  for (std::size_t k = 0; k < poses.size(); ++k) {
    // Each view's turn from the first, measured and recorded.
    const Eigen::AngleAxisd aa((poses[k] * poses[0].inverse()).linear());
    r.recorded_deg.push_back(angles[k] - angles[0]);
    r.measured_deg.push_back((aa.axis().dot(direction) >= 0 ? 1 : -1) * aa.angle() * 180 / std::numbers::pi);
    angle2 += std::pow(r.measured_deg.back() - r.recorded_deg.back(), 2);
  }
  for (const auto& M : motion) {
    const Eigen::AngleAxisd aa(M.linear());
    residual2 += ((Eigen::Matrix3d::Identity() - M.linear()) * point - M.translation()).squaredNorm();
    spread2 += std::pow(std::acos(std::min(1.0, std::abs(aa.axis().dot(direction)))) * 180 / std::numbers::pi, 2);
  }
  r.angle_rms_deg = std::sqrt(angle2 / static_cast<double>(poses.size() - 1));
  r.axis_residual = std::sqrt(residual2 / static_cast<double>(motion.size()));
  r.direction_spread_deg = std::sqrt(spread2 / static_cast<double>(motion.size()));
  return r;
}

}  // namespace scanpipe
