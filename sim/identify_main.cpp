// nmpc-identify: the drive's dead time, lags and acceleration limits from a
// log (sim/identify.hpp, docs/identify.md).
//
//   nmpc-identify FILE.csv   -> the estimates with their intervals, then the
//                               config keys to merge into nmpcd's config
#include <cstdio>
#include <string>

#include "sim/identify.hpp"

int main(int argc, char** argv) {
  const std::string usage =
      "usage: nmpc-identify FILE.csv\n"
      "  FILE.csv: nmpcd's telemetry (telemetry.csv) or nmpc-aria-bridge's --truth-csv / --odom-csv log,\n"
      "  recorded while the robot ran steps and ramps in v and omega (config/identify-excitation.json).\n"
      "  Prints the dead time, tau_v, tau_omega and the acceleration limits with their intervals,\n"
      "  then the config keys to merge into nmpcd's config (stdout). Exit 1 on bad input or too\n"
      "  little excitation, naming what is missing.\n";
  if (argc != 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    std::fputs(usage.c_str(), argc == 2 ? stdout : stderr);
    return argc == 2 ? 0 : 2;
  }
  try {
    const nmpc::identify::Log log = nmpc::identify::read_log(argv[1]);
    const nmpc::identify::Result r = nmpc::identify::identify(log);
    std::fputs(nmpc::identify::report(log, r).c_str(), stdout);
    std::fputs("\nconfig keys to merge into nmpcd's config:\n", stdout);
    std::fputs(nmpc::identify::config_section(r).c_str(), stdout);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc-identify: %s\n", e.what());
    return 1;
  }
}
