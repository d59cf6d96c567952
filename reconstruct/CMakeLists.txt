# Structured-light reconstruction: decoding to projector coordinates, triangulation.
add_library(scanpipe_reconstruct STATIC reconstruct.cpp)
target_link_libraries(scanpipe_reconstruct PUBLIC scanpipe_core PRIVATE scanpipe_warnings)
