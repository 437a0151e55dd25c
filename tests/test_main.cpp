// Catch's main and implementation. The implementation instantiates std::regex (for its
// Matches matcher), and GCC 12 with -O2 and -fsanitize=address reports -Wmaybe-uninitialized
// inside libstdc++'s regex automaton: a std::function moved out of a state that is fully
// constructed, a false positive of the sanitizer's instrumentation. It is silenced here, for
// this one include, rather than for the whole build.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#define CATCH_CONFIG_MAIN
#include <catch2/catch.hpp>
#pragma GCC diagnostic pop
