# Frame sources: replay of recordings and GigE Vision cameras through Aravis.
add_library(scanpipe_acquire STATIC acquire.cpp)
target_link_libraries(scanpipe_acquire PUBLIC scanpipe_core PRIVATE PkgConfig::ARAVIS scanpipe_warnings)
