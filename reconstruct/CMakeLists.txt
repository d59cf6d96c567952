# Structured-light reconstruction: decoding to projector coordinates, triangulation.
add_library(scanpipe_reconstruct STATIC reconstruct.cpp calibrate.cpp)
target_link_libraries(scanpipe_reconstruct PUBLIC scanpipe_core PRIVATE opencv_calib3d opencv_imgproc scanpipe_warnings)
