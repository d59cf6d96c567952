# Structured-light reconstruction: decoding to projector coordinates, triangulation.
add_library(scanpipe_reconstruct STATIC reconstruct.cpp calibrate.cpp)
target_link_libraries(scanpipe_reconstruct PUBLIC scanpipe_core PRIVATE opencv_calib3d opencv_imgproc scanpipe_warnings)
# The decoder's pixel loops vectorize only when the compiler may evaluate both arms of a
# select: we never read floating-point exception flags or errno, and results are unchanged
# (no reassociation, unlike -ffast-math).
set_source_files_properties(reconstruct.cpp PROPERTIES COMPILE_OPTIONS "-fno-trapping-math;-fno-math-errno")
