cmake_minimum_required(VERSION 3.25)
project(scanpipe VERSION 0.1.0 LANGUAGES CXX)

# Release unless told otherwise: the tools are used on large clouds.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(SCANPIPE_WERROR "Treat warnings as errors (CI)" OFF)
option(SCANPIPE_BENCH "Build the benchmarks and their peer libraries (CGAL)" OFF)
option(SCANPIPE_TESTS "Build the GoogleTest suites" ON)
option(SCANPIPE_FUZZ "Build the libFuzzer targets (clang)" OFF)
set(SCANPIPE_SANITIZE "" CACHE STRING "Sanitizers for every target: address,undefined or thread")

if(SCANPIPE_SANITIZE)
  # Every error is fatal, so a report fails the test that caused it.
  add_compile_options(-fsanitize=${SCANPIPE_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all -g)
  add_link_options(-fsanitize=${SCANPIPE_SANITIZE})
endif()
if(SCANPIPE_FUZZ)
  # Coverage for libFuzzer in every library the targets reach.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_path(NANOFLANN_INCLUDE_DIR nanoflann.hpp REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgcodecs imgproc calib3d highgui)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET aravis-0.8)
pkg_check_modules(LIBUSB REQUIRED IMPORTED_TARGET libusb-1.0)
find_package(Ceres REQUIRED)

# One warnings target shared by every library, test and tool of the project.
add_library(scanpipe_warnings INTERFACE)
target_compile_options(scanpipe_warnings INTERFACE -Wall -Wextra -Wpedantic
  $<$<BOOL:${SCANPIPE_WERROR}>:-Werror>)

# Where the set-up script extracts CGAL's demo data (never committed).
set(SCANPIPE_DATA_DIR "${CMAKE_SOURCE_DIR}/data" CACHE PATH "Extracted CGAL demo data")

add_subdirectory(core)
add_subdirectory(simplify)
add_subdirectory(sim)
add_subdirectory(reconstruct)
add_subdirectory(acquire)
add_subdirectory(registration)
add_subdirectory(pipeline)
add_subdirectory(app)

if(SCANPIPE_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SCANPIPE_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
if(SCANPIPE_BENCH)
  add_subdirectory(bench)
endif()
