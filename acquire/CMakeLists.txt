# Acquisition: Aravis cameras, window and DLPC350 projectors, the capture sequencer,
# recording and replay.
add_library(scanpipe_acquire STATIC
  pixels.cpp gvcp.cpp aravis_camera.cpp sequencer.cpp recorder.cpp replay.cpp window_projector.cpp dlpc350.cpp)
target_link_libraries(scanpipe_acquire PUBLIC scanpipe_core PRIVATE PkgConfig::ARAVIS PkgConfig::LIBUSB opencv_highgui Threads::Threads scanpipe_warnings)
