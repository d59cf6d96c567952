# The command's wiring as a library (subcommands, progress display), and the executable.
add_library(scanpipe_app STATIC commands.cpp acquire_commands.cpp merge_command.cpp scan_command.cpp render_command.cpp options.cpp terminal.cpp)
target_link_libraries(scanpipe_app
  PUBLIC scanpipe_pipeline scanpipe_simplify scanpipe_sim scanpipe_reconstruct scanpipe_core CLI11::CLI11 nlohmann_json::nlohmann_json
  PRIVATE scanpipe_warnings)

add_executable(scanpipe main.cpp)
target_link_libraries(scanpipe PRIVATE scanpipe_app scanpipe_warnings)
