#pragma once
// The pinhole camera with Brown-Conrady distortion (OpenCV's model and coefficient order),
// over the calibration a recording stores.
#include <Eigen/Core>

#include "core/recording.hpp"

namespace scanpipe {

// The undistorted ray (x, y, 1) of pixel (u, v), pixel centres at integers (fixed-point
// inversion of the distortion, as OpenCV's undistortPoints).
Eigen::Vector3d undistort_ray(const DeviceCalibration& c, double u, double v);

// The distorted pixel of a point in the device frame.
Eigen::Vector2d project_distorted(const DeviceCalibration& c, const Eigen::Vector3d& p);

}  // namespace scanpipe
