# The stages composed into jobs: opening a rig's devices, recording, merge, scan and
# replay. Depends on the stage libraries' public headers only.
add_library(scanpipe_pipeline STATIC capture.cpp merge.cpp scan.cpp report.cpp)
target_link_libraries(scanpipe_pipeline PUBLIC scanpipe_acquire scanpipe_sim scanpipe_registration scanpipe_simplify scanpipe_reconstruct scanpipe_core PRIVATE scanpipe_warnings)
