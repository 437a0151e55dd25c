# libFuzzer targets; configure with CXX=clang++ -DNMPC_FUZZ=ON (scripts/fuzz.sh does).
foreach(target robot_link config control)
  add_executable(fuzz_${target} fuzz_${target}.cpp)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
target_link_libraries(fuzz_robot_link PRIVATE nmpc_protocol)
target_link_libraries(fuzz_config PRIVATE nmpc_config)
target_link_libraries(fuzz_control PRIVATE nmpc_config)
