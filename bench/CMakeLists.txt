add_executable(nmpc-bench nmpc_bench.cpp)
target_link_libraries(nmpc-bench PRIVATE nmpc_app)
target_compile_definitions(nmpc-bench PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
