// nmpc-score: scores a run over TCP from the files it left (sim/score.hpp) and
// writes what the plots need, so that Python only draws.
//
//   nmpc-score RUN_DIR     -> RUN_DIR/summary.json, RUN_DIR/reference.csv
//
// RUN_DIR holds config.json, truth.csv (the bridge's true path), telemetry.csv
// (nmpcd's) and robot.json (the bridge's summary). reference.csv is the task's
// reference at every true-path time (t, x, y, theta, v, omega).
#include <cstdio>
#include <fstream>
#include <string>

#include "app/setup.hpp"
#include "sim/score.hpp"

int main(int argc, char** argv) {
  if (argc != 2 || std::string(argv[1]) == "--help") {
    std::fputs("usage: nmpc-score RUN_DIR   (writes RUN_DIR/summary.json and RUN_DIR/reference.csv)\n",
               argc == 2 ? stdout : stderr);
    return argc == 2 ? 0 : 2;
  }
  const std::string dir = argv[1];
  try {
    const nmpc::sim::RunScore s = nmpc::sim::score_run_dir(dir);
    std::ofstream(dir + "/summary.json") << nmpc::sim::to_json(s).dump(2) << "\n";
    // The reference the run was scored against, for the plots.
    const nmpc::config::Config c = nmpc::config::load_file(dir + "/config.json");
    std::ifstream truth(dir + "/truth.csv");
    std::vector<nmpc::sim::PathSample> times;
    std::string line;
    std::getline(truth, line);
    while (std::getline(truth, line))
      if (!line.empty()) times.push_back({std::stod(line), 0, 0, 0, 0, 0});
    std::ofstream ref(dir + "/reference.csv");
    ref << "t,x,y,theta,v,omega\n";
    char b[160];
    for (const auto& r : nmpc::sim::sample_reference(*nmpc::make_reference(c.task), times)) {
      std::snprintf(b, sizeof b, "%.4f,%.9g,%.9g,%.9g,%.6g,%.6g\n", r.t, r.x, r.y, r.theta, r.v, r.omega);
      ref << b;
    }
    std::printf("%s\n", nmpc::sim::to_json(s).dump().c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc-score: %s\n", e.what());
    return 1;
  }
}
