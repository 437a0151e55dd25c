// process.realtime_priority: SCHED_FIFO for nmpcd's I/O and solver threads
// where the process may have it; one warning, and service as usual, where not.
#include <catch2/catch.hpp>

#include <dirent.h>
#include <sched.h>

#include <cstdlib>
#include <string>

#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;

namespace {

// Threads of pid running SCHED_FIFO.
int fifo_threads(int pid) {
  int n = 0;
  const std::string dir = "/proc/" + std::to_string(pid) + "/task";
  if (DIR* d = ::opendir(dir.c_str())) {
    while (const dirent* e = ::readdir(d)) {
      const int tid = std::atoi(e->d_name);
      if (tid > 0 && ::sched_getscheduler(tid) == SCHED_FIFO) ++n;
    }
    ::closedir(d);
  }
  return n;
}

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto i = text.find(what); i != std::string::npos; i = text.find(what, i + 1)) ++n;
  return n;
}

const json kPriority = {{"process", {{"realtime_priority", 5}}}};

}  // namespace

TEST_CASE("Realtime priority: without the privilege, one warning and the robot is served") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  Listener bridge(rp);
  const std::string cfg = write_config(dir.path, "nmpcd.json", "ps-mocap", rp, cp, kPriority);
  // No CAP_SYS_NICE / CAP_IPC_LOCK even for root, and no RLIMIT_RTPRIO.
  Process nmpcd({"/bin/sh", "-c",
                 "ulimit -r 0 && exec setpriv --inh-caps=-sys_nice,-ipc_lock --bounding-set=-sys_nice,-ipc_lock " +
                     binary("nmpcd") + " --config " + cfg},
                dir.path + "/nmpcd.log");
  Conn link = bridge.accept(10s);
  REQUIRE(link.ok());
  REQUIRE(link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  link.send("STATUS 1 1.1508 1.5571 0.0195 0 0\n");
  CHECK(is_cmd_for(link.line(30s), "1"));
  const std::string log = slurp(dir.path + "/nmpcd.log");
  INFO(log);
  CHECK(count(log, "process.realtime_priority 5:") == 1);
  CHECK(log.find("running on without it") != std::string::npos);
  CHECK(fifo_threads(nmpcd.pid()) == 0);
}

TEST_CASE("Realtime priority: with the privilege, the I/O and solver threads run SCHED_FIFO") {
  if (std::system("chrt -f 1 true > /dev/null 2>&1") != 0) {
    WARN("this process may not use SCHED_FIFO: the privileged case is not checked here");
    return;
  }
  Scripted s(kPriority);
  s.link.send("STATUS 1 1.1508 1.5571 0.0195 0 0\n");
  CHECK(is_cmd_for(s.link.line(30s), "1"));
  CHECK(fifo_threads(s.nmpcd->pid()) >= 2);  // the I/O thread and the solver's
  CHECK(s.log().find("realtime priority 5 (SCHED_FIFO") != std::string::npos);
}
