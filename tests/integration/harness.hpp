// Real processes and real sockets on loopback for the integration tests.
#pragma once

#include <chrono>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace nmpc::it {

// A free TCP port on 127.0.0.1 (bound, read, released).
int free_port();

// A scratch folder under /tmp, removed at destruction.
struct TempDir {
  TempDir();
  ~TempDir();
  std::string path;
};

// Scenario file with its ports and extra keys replaced, written to dir/name.
std::string write_config(const std::string& dir, const std::string& name, const std::string& scenario,
                         int robot_port, int control_port, const nlohmann::json& patch = nlohmann::json::object());

// A child process with stdout and stderr in a log file.
class Process {
 public:
  Process(const std::vector<std::string>& argv, const std::string& log_path);
  ~Process();  // SIGKILL if still running
  void signal(int sig);
  // Exit code (or 128 + signal) once it ended within timeout, else nullopt.
  std::optional<int> wait(std::chrono::milliseconds timeout);
  bool running();
  int pid() const { return pid_; }

 private:
  int pid_ = -1;
  std::optional<int> status_;
};

// A line-oriented TCP peer (client or accepted server side).
class Conn {
 public:
  Conn() = default;
  explicit Conn(int fd) : fd_(fd) {}
  Conn(Conn&& o) noexcept : fd_(o.fd_), buf_(std::move(o.buf_)) { o.fd_ = -1; }
  Conn& operator=(Conn&& o) noexcept;
  ~Conn();
  static Conn connect(int port, std::chrono::milliseconds timeout);
  bool ok() const { return fd_ >= 0; }
  void send(const std::string& bytes);
  // Next line without LF, or nullopt on timeout / EOF.
  std::optional<std::string> line(std::chrono::milliseconds timeout);
  // True once the peer closed the connection (within timeout).
  bool closed(std::chrono::milliseconds timeout);
  void close();

 private:
  int fd_ = -1;
  std::string buf_;
  bool eof_ = false;
};

// A listening socket standing in for the robot bridge.
class Listener {
 public:
  explicit Listener(int port);
  ~Listener();
  Conn accept(std::chrono::milliseconds timeout);
  void close();

 private:
  int fd_ = -1;
};

std::string binary(const char* name);  // path of a built executable
std::string source_dir();

// nmpc-fake-robot on cfg (robot_args follow --config), then nmpcd on the same
// config once the robot listens; their logs are dir/robot.log and dir/nmpcd.log.
struct FakeRobotRun {
  FakeRobotRun(const std::string& dir, const std::string& cfg, const std::vector<std::string>& robot_args);
  Process robot;
  Process nmpcd;
};

}  // namespace nmpc::it
