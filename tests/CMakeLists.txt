find_package(GTest REQUIRED)
include(GoogleTest)

add_library(scanpipe_test_support STATIC support.cpp)
target_link_libraries(scanpipe_test_support PUBLIC scanpipe_core GTest::gtest PRIVATE scanpipe_warnings)
target_compile_definitions(scanpipe_test_support PUBLIC
  SCANPIPE_DATA_DIR="${SCANPIPE_DATA_DIR}" SCANPIPE_TESTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}" SCANPIPE_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config" SCANPIPE_BIN="$<TARGET_FILE:scanpipe>")

foreach(suite core_io core_kdtree core_ray_bins core_normals core_sampling core_patterns simplify metrics baselines app_cli bad_inputs interop)
  add_executable(test_${suite} test_${suite}.cpp)
  target_link_libraries(test_${suite} PRIVATE scanpipe_test_support scanpipe_simplify GTest::gtest_main scanpipe_warnings)
  add_dependencies(test_${suite} scanpipe)
  gtest_discover_tests(test_${suite} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endforeach()

add_executable(test_sim test_sim.cpp)
target_link_libraries(test_sim PRIVATE scanpipe_test_support scanpipe_sim GTest::gtest_main scanpipe_warnings)
gtest_discover_tests(test_sim DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

add_executable(test_camera test_camera.cpp)
target_link_libraries(test_camera PRIVATE scanpipe_test_support scanpipe_pipeline scanpipe_reconstruct GTest::gtest_main scanpipe_warnings)
gtest_discover_tests(test_camera DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)

add_executable(test_reconstruct test_reconstruct.cpp)
target_link_libraries(test_reconstruct PRIVATE scanpipe_test_support scanpipe_reconstruct scanpipe_sim GTest::gtest_main scanpipe_warnings)
gtest_discover_tests(test_reconstruct DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

add_executable(test_registration test_registration.cpp)
target_link_libraries(test_registration PRIVATE scanpipe_test_support scanpipe_registration scanpipe_reconstruct scanpipe_sim Ceres::ceres GTest::gtest_main scanpipe_warnings)
gtest_discover_tests(test_registration DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

add_executable(test_bad_recordings test_bad_recordings.cpp)
target_link_libraries(test_bad_recordings PRIVATE scanpipe_test_support GTest::gtest_main scanpipe_warnings)
add_dependencies(test_bad_recordings scanpipe)
gtest_discover_tests(test_bad_recordings DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

add_executable(test_fuzz_regressions test_fuzz_regressions.cpp)
target_link_libraries(test_fuzz_regressions PRIVATE scanpipe_test_support scanpipe_sim GTest::gtest_main scanpipe_warnings)
gtest_discover_tests(test_fuzz_regressions DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

# The standalone fake camera of Debian's aravis-tools: a camera program of its own.
add_executable(test_camera_standalone test_camera_standalone.cpp)
target_link_libraries(test_camera_standalone PRIVATE scanpipe_test_support scanpipe_acquire GTest::gtest_main scanpipe_warnings)
add_dependencies(test_camera_standalone scanpipe)
gtest_discover_tests(test_camera_standalone DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)

add_executable(test_acquire_units test_acquire_units.cpp)
target_link_libraries(test_acquire_units PRIVATE scanpipe_test_support scanpipe_acquire scanpipe_sim GTest::gtest_main scanpipe_warnings)
gtest_discover_tests(test_acquire_units DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

# The window projector on Xvfb (installed by scripts/setup.sh).
find_package(X11 REQUIRED)
add_executable(test_window_projector test_window_projector.cpp)
target_link_libraries(test_window_projector PRIVATE scanpipe_test_support scanpipe_acquire X11::X11 GTest::gtest_main scanpipe_warnings)
gtest_discover_tests(test_window_projector DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)

add_executable(test_merge test_merge.cpp)
target_link_libraries(test_merge PRIVATE scanpipe_test_support scanpipe_pipeline GTest::gtest_main scanpipe_warnings)
add_dependencies(test_merge scanpipe)
gtest_discover_tests(test_merge DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

# The README's examples, run as written in a fresh folder (scripts/readme_examples.sh):
# the README and what it claims cannot drift apart. RUN_SERIAL: its fake camera serves
# on 127.0.0.1, and its renders want both cores.
add_test(NAME ReadmeExamples.RunAsWritten COMMAND ${CMAKE_SOURCE_DIR}/scripts/readme_examples.sh ${CMAKE_SOURCE_DIR}/README.md ${CMAKE_BINARY_DIR})
set_tests_properties(ReadmeExamples.RunAsWritten PROPERTIES TIMEOUT 900 RUN_SERIAL TRUE)

add_executable(test_pipeline test_pipeline.cpp)
target_link_libraries(test_pipeline PRIVATE scanpipe_test_support scanpipe_pipeline opencv_imgproc GTest::gtest_main scanpipe_warnings)
add_dependencies(test_pipeline scanpipe)
# Alone, as the camera tests are: its scans stream from the fake GigE camera, and beside the
# registration tests on both cores a trigger once went unanswered four times (the stream's
# packets late); the suite takes about 13 s.
gtest_discover_tests(test_pipeline DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)
