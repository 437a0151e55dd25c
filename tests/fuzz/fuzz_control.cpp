// libFuzzer target: arbitrary control-API request lines, with and without a
// token. Each is a valid request or a ConfigError with a message; nothing else.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "config/control_request.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string line(reinterpret_cast<const char*>(data), size);
  for (const char* token : {"", "s3cret"}) {
    try {
      const auto r = nmpc::config::parse_control_request(line, token, "/base");
      if (r.kind == nmpc::config::ControlRequest::Kind::SetObstacles)
        for (const auto& o : r.obstacles)
          if (!(o.r > 0)) std::abort();
    } catch (const nmpc::config::ConfigError& e) {
      if (std::string(e.what()).empty()) std::abort();
    }
  }
  return 0;
}
