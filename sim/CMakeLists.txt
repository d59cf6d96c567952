# The virtual scanner rig: rig files, the built-in part, rendering with ground truth,
# recordings, and the fake GigE Vision camera that serves rendered frames.
add_library(scanpipe_sim STATIC rig.cpp render.cpp record.cpp camera.cpp)
target_link_libraries(scanpipe_sim PUBLIC scanpipe_core PRIVATE PkgConfig::ARAVIS scanpipe_warnings)
