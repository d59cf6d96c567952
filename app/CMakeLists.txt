add_executable(scanpipe main.cpp commands.cpp terminal.cpp)
target_link_libraries(scanpipe PRIVATE scanpipe_simplify scanpipe_core CLI11::CLI11 nlohmann_json::nlohmann_json scanpipe_warnings)
