# libFuzzer targets (clang only): one executable per reader, all from fuzz_target.cpp.
# Built with -DSCANPIPE_FUZZ=ON (scripts/sanitize.sh); run by scripts/fuzz.sh.
set(readers ply pcd xyz off manifest rig config)
set(index 1)
foreach(reader ${readers})
  add_executable(fuzz_${reader} fuzz_target.cpp)
  target_compile_definitions(fuzz_${reader} PRIVATE SCANPIPE_FUZZ_TARGET=${index})
  target_compile_options(fuzz_${reader} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${reader} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(fuzz_${reader} PRIVATE scanpipe_core scanpipe_sim scanpipe_warnings)
  math(EXPR index "${index} + 1")
endforeach()
