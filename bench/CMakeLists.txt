# Benchmarks and their peer libraries build only with -DSCANPIPE_BENCH=ON (CI stays lean).
find_package(CGAL REQUIRED)
find_package(TBB QUIET)

function(scanpipe_bench name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE scanpipe_simplify scanpipe_core scanpipe_warnings ${ARGN})
  target_compile_definitions(${name} PRIVATE SCANPIPE_DATA_DIR="${SCANPIPE_DATA_DIR}")
endfunction()

scanpipe_bench(bench_io)
scanpipe_bench(bench_normals CGAL::CGAL)
if(TBB_FOUND)
  target_link_libraries(bench_normals PRIVATE TBB::tbb)
  target_compile_definitions(bench_normals PRIVATE CGAL_LINKED_WITH_TBB)
endif()
scanpipe_bench(bench_simplify CGAL::CGAL nlohmann_json::nlohmann_json)
scanpipe_bench(bench_render scanpipe_sim)
