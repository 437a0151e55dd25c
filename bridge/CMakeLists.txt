# nmpc-aria-bridge: only configured when libAria was found (top-level CMakeLists.txt).
add_executable(nmpc-aria-bridge aria_bridge.cpp)
target_include_directories(nmpc-aria-bridge SYSTEM PRIVATE ${ARIA_INCLUDE_DIR})
target_link_libraries(nmpc-aria-bridge PRIVATE nmpc_bridge nmpc_config ${ARIA_LIBRARY} ${CMAKE_DL_LIBS} rt Threads::Threads)
# libAria's headers are not -Wextra clean; keep our warnings for our code only.
target_compile_options(nmpc-aria-bridge PRIVATE -Wno-unused-parameter)
# nmpc-aria-crosser: a second AMRISim robot driven across the route (scripts/amrisim_test.sh).
add_executable(nmpc-aria-crosser aria_crosser.cpp)
target_include_directories(nmpc-aria-crosser SYSTEM PRIVATE ${ARIA_INCLUDE_DIR})
target_link_libraries(nmpc-aria-crosser PRIVATE ${ARIA_LIBRARY} ${CMAKE_DL_LIBS} rt Threads::Threads)
target_compile_options(nmpc-aria-crosser PRIVATE -Wno-unused-parameter)
