// libFuzzer target: arbitrary text as a config file. It either loads, with
// every value inside its documented range, or throws ConfigError; nothing else.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "config/config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const nmpc::config::Config c = nmpc::config::load_text(text, "fuzz.json", "/base");
    if (c.steps < 1 || c.steps > 1000 || !(c.dt_s > 0) || c.substeps < 1) std::abort();
    if (!(c.v_mps[0] <= 0 && 0 <= c.v_mps[1]) || !(c.omega_radps[0] <= 0 && 0 <= c.omega_radps[1])) std::abort();
    if (!(c.R[0] > 0 && c.R[1] > 0) || !(c.robot.status_timeout_s > 0)) std::abort();
    for (const auto& o : c.obstacles)
      if (!(o.r > 0)) std::abort();
  } catch (const nmpc::config::ConfigError&) {
  }
  return 0;
}
