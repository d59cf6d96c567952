# The virtual scanner rig: rig files, the built-in part, rendering with ground truth,
# recordings, and the fake GigE Vision camera that serves rendered frames.
add_library(scanpipe_sim STATIC rig.cpp render.cpp record.cpp camera.cpp)
target_link_libraries(scanpipe_sim PUBLIC scanpipe_core PRIVATE PkgConfig::ARAVIS scanpipe_warnings)
# The renderer's per-pixel selects compile to conditional moves and blends only when the
# compiler may evaluate both arms: we never read floating-point exception flags or errno,
# and results are unchanged (no reassociation, unlike -ffast-math).
set_source_files_properties(render.cpp PROPERTIES COMPILE_OPTIONS "-fno-trapping-math;-fno-math-errno")
# The default rig when the executable finds none beside it (sim::default_rig_path).
set_property(SOURCE rig.cpp APPEND PROPERTY COMPILE_DEFINITIONS SCANPIPE_SOURCE_CONFIG="${PROJECT_SOURCE_DIR}/config")
