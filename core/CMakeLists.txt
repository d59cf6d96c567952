add_library(scanpipe_core STATIC
  error.cpp point_cloud.cpp io_detail.cpp columns.cpp ply.cpp pcd.cpp xyz_off.cpp io.cpp
  memory.cpp outputs.cpp sampling.cpp kdtree.cpp ray_bins.cpp normals.cpp config.cpp patterns.cpp recording.cpp camera_model.cpp picture.cpp)
target_include_directories(scanpipe_core PUBLIC ${PROJECT_SOURCE_DIR} ${NANOFLANN_INCLUDE_DIR})
target_link_libraries(scanpipe_core
  PUBLIC Eigen3::Eigen fmt::fmt OpenMP::OpenMP_CXX yaml-cpp opencv_core opencv_imgcodecs nlohmann_json::nlohmann_json
  PRIVATE
  scanpipe_warnings)
