// nmpcd: NMPC daemon for nonholonomic wheeled robots.
//   nmpcd --config FILE | --check-config FILE | --help | --version
#include <spdlog/spdlog.h>

#include <boost/asio.hpp>
#include <cstdio>
#include <cstring>
#include <string>

#include "config/config.hpp"
#include "daemon/persist.hpp"
#include "daemon/preflight.hpp"
#include "daemon/service.hpp"
#include "app/setup.hpp"
#include "git_rev.hpp"

namespace {

const char* kUsage =
    "usage: nmpcd --config FILE        run the controller\n"
    "       nmpcd --check-config FILE  check FILE and the machine as a start would (Ipopt options, trajectory\n"
    "                                  file, state file, the folders written, the control port; one test solve)\n"
    "       nmpcd --help | --version\n"
    "\n"
    "nmpcd connects to the robot bridge at robot.host:robot.port (protocol v1, see README),\n"
    "answers every STATUS with CMD or STOP, and serves the JSON control API on\n"
    "control.host:control.port. SIGINT/SIGTERM send STOP shutdown to the robot and exit 0.\n";

spdlog::level::level_enum level_of(const std::string& s) {
  return spdlog::level::from_str(s);  // validated by the config loader
}

}  // namespace

int main(int argc, char** argv) {
  if (argc == 2 && (!std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h"))) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  if (argc == 2 && !std::strcmp(argv[1], "--version")) {
    std::printf("nmpcd %s (git %s, Ipopt %s)\n", NMPCD_VERSION, NMPCD_GIT_REV, nmpc::ipopt_version());
    return 0;
  }
  if (argc != 3 || (std::strcmp(argv[1], "--config") && std::strcmp(argv[1], "--check-config"))) {
    std::fputs(kUsage, stderr);
    return 2;
  }
  const bool check_only = !std::strcmp(argv[1], "--check-config");
  try {
    nmpc::config::Config cfg = nmpc::config::load_file(argv[2]);
    spdlog::set_level(level_of(cfg.log_level));
    // What a start needs of the machine: the files written, the port bound.
    std::vector<std::string> notes;
    const std::vector<std::string> problems =
        nmpc::preflight(cfg, check_only ? nmpc::Preflight::Check : nmpc::Preflight::Start, &notes);
    for (const std::string& n : notes) spdlog::info("{}", n);
    if (!problems.empty()) {
      std::string all = problems.front();
      for (std::size_t i = 1; i < problems.size(); ++i) all += "\nnmpcd: " + problems[i];
      throw std::runtime_error(all);
    }
    if (check_only) {
      // Ipopt options and the trajectory file are checked here, and one solve runs.
      if (!cfg.state_file.empty()) {  // a state file nmpcd would refuse at start
        const std::size_t slash = cfg.file.find_last_of('/');
        nmpc::load_state(cfg.state_file, slash == std::string::npos ? "." : cfg.file.substr(0, slash));
      }
      const std::string problem = nmpc::check_one_solve(cfg);
      if (!problem.empty()) throw std::runtime_error(cfg.file + ": " + problem);
      const std::vector<std::string> warnings = nmpc::config::config_warnings(cfg);
      for (const std::string& w : warnings) spdlog::warn("{}", w);
      std::printf("%s: ok%s\n", argv[2], warnings.empty() ? "" : warnings.size() == 1 ? " (with the warning above)" : " (with the warnings above)");
      return 0;
    }
    boost::asio::io_context io;
    nmpc::Service service(io, std::move(cfg));
    service.start();
    io.run();
    spdlog::info("nmpcd: stopped");
    return 0;
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    std::fprintf(stderr, "nmpcd: %s\n", e.what());
    return 1;
  }
}
