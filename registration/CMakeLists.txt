# Registration: point-to-plane ICP solved with Ceres.
add_library(scanpipe_registration STATIC registration.cpp multiview.cpp coarse.cpp pair_form.cpp)
target_link_libraries(scanpipe_registration PUBLIC scanpipe_core PRIVATE Ceres::ceres scanpipe_warnings)
