add_library(scanpipe_simplify STATIC simplify.cpp cube_grid.cpp metrics.cpp baselines.cpp denoise.cpp)
target_link_libraries(scanpipe_simplify PUBLIC scanpipe_core PRIVATE scanpipe_warnings)
