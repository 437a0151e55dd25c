#include "tests/integration/harness.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstring>
#include <ctime>
#include <random>
#include <filesystem>
#include <cstdlib>
#include <fstream>
#include <stdexcept>
#include <thread>

extern char** environ;

namespace nmpc::it {

using Clock = std::chrono::steady_clock;

// Below Linux's ephemeral range (32768-60999), so that no outgoing connection
// takes the port while the test has it closed, and a free one at that.
int free_port() {
  static std::mt19937 rng(static_cast<unsigned>(::getpid()) * 7919u + static_cast<unsigned>(::time(nullptr)));
  std::uniform_int_distribution<int> d(20000, 32000);
  for (int attempt = 0; attempt < 200; ++attempt) {
    const int port = d(rng);
    const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<uint16_t>(port));
    const bool ok = ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    ::close(fd);
    if (ok) return port;
  }
  throw std::runtime_error("no free port found");
}

TempDir::TempDir() {
  char tmpl[] = "/tmp/nmpc-it-XXXXXX";
  if (!::mkdtemp(tmpl)) throw std::runtime_error("mkdtemp failed");
  path = tmpl;
}
TempDir::~TempDir() {
  std::error_code ec;
  std::filesystem::remove_all(path, ec);
}

std::string source_dir() { return NMPC_SOURCE_DIR; }
// NMPC_TEST_NMPCD: another nmpcd to run the wire tests against (e.g. a build
// of an older commit, to show that a test fails there).
std::string binary(const char* name) {
  const char* other = std::getenv("NMPC_TEST_NMPCD");
  if (other && *other && std::string(name) == "nmpcd") return other;
  return std::string(NMPC_BINARY_DIR) + "/" + name;
}

std::string write_config(const std::string& dir, const std::string& name, const std::string& scenario,
                         int robot_port, int control_port, const nlohmann::json& patch) {
  std::ifstream in(source_dir() + "/config/scenarios/" + scenario + ".json");
  nlohmann::json j = nlohmann::json::parse(in);
  j["robot"]["port"] = robot_port;
  j["control"]["port"] = control_port;
  j.merge_patch(patch);
  const std::string path = dir + "/" + name;
  std::ofstream(path) << j.dump(2);
  return path;
}

Process::Process(const std::vector<std::string>& argv, const std::string& log_path) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const pid_t parent = ::getpid();
  pid_ = ::fork();
  if (pid_ < 0) throw std::runtime_error("cannot start " + argv[0]);
  if (pid_ == 0) {
    // Child: die with the test process, however it ends, so that no nmpcd is
    // left behind to connect to a later test's port.
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(127);
    const int fd = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (fd >= 0) {
      ::dup2(fd, 1);
      ::dup2(fd, 2);
    }
    ::execve(args[0], args.data(), environ);
    ::_exit(127);
  }
}

Process::~Process() {
  if (running()) {
    ::kill(pid_, SIGKILL);
    wait(std::chrono::seconds(5));
  }
}

void Process::signal(int sig) { ::kill(pid_, sig); }

std::optional<int> Process::wait(std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  while (!status_) {
    int st = 0;
    const pid_t r = ::waitpid(pid_, &st, WNOHANG);
    if (r == pid_) status_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
    else if (Clock::now() > end) break;
    else std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return status_;
}

bool Process::running() { return !wait(std::chrono::milliseconds(0)).has_value(); }

Conn& Conn::operator=(Conn&& o) noexcept {
  close();
  fd_ = o.fd_;
  buf_ = std::move(o.buf_);
  eof_ = o.eof_;
  o.fd_ = -1;
  return *this;
}
Conn::~Conn() { close(); }
void Conn::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

Conn Conn::connect(int port, std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  while (Clock::now() < end) {
    const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<uint16_t>(port));
    if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0) {
      int one = 1;
      ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
      return Conn(fd);
    }
    ::close(fd);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return Conn();
}

void Conn::send(const std::string& bytes) {
  std::size_t off = 0;
  while (off < bytes.size()) {
    const ssize_t n = ::send(fd_, bytes.data() + off, bytes.size() - off, MSG_NOSIGNAL);
    if (n <= 0) return;
    off += static_cast<std::size_t>(n);
  }
}

std::optional<std::string> Conn::line(std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  for (;;) {
    const auto nl = buf_.find('\n');
    if (nl != std::string::npos) {
      std::string l = buf_.substr(0, nl);
      buf_.erase(0, nl + 1);
      return l;
    }
    if (eof_ || fd_ < 0) return std::nullopt;
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now()).count();
    if (left <= 0) return std::nullopt;
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left)) <= 0) continue;
    char b[4096];
    const ssize_t n = ::recv(fd_, b, sizeof b, 0);
    if (n <= 0) eof_ = true;
    else buf_.append(b, static_cast<std::size_t>(n));
  }
}

bool Conn::closed(std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  while (!eof_ && Clock::now() < end) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, 20) <= 0) continue;
    char b[4096];
    const ssize_t n = ::recv(fd_, b, sizeof b, 0);
    if (n <= 0) eof_ = true;
    else buf_.append(b, static_cast<std::size_t>(n));
  }
  return eof_;
}

Listener::Listener(int port) {
  fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  int one = 1;
  ::setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<uint16_t>(port));
  if (::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(fd_, 8) != 0)
    throw std::runtime_error("cannot listen on port " + std::to_string(port) + ": " + std::strerror(errno));
}
Listener::~Listener() { close(); }
void Listener::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

Conn Listener::accept(std::chrono::milliseconds timeout) {
  pollfd p{fd_, POLLIN, 0};
  if (::poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return Conn();
  const int c = ::accept4(fd_, nullptr, nullptr, SOCK_CLOEXEC);  // not inherited by children
  if (c < 0) return Conn();
  int one = 1;
  ::setsockopt(c, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  return Conn(c);
}

namespace {
std::vector<std::string> fake_robot_argv(const std::string& cfg, const std::vector<std::string>& args) {
  std::vector<std::string> argv{binary("nmpc-fake-robot"), "--config", cfg};
  argv.insert(argv.end(), args.begin(), args.end());
  return argv;
}
// nmpcd starts a moment after the robot, so that its first connect finds the robot listening.
std::vector<std::string> nmpcd_argv_after_robot(const std::string& cfg) {
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  return {binary("nmpcd"), "--config", cfg};
}
}  // namespace

FakeRobotRun::FakeRobotRun(const std::string& dir, const std::string& cfg, const std::vector<std::string>& robot_args)
    : robot(fake_robot_argv(cfg, robot_args), dir + "/robot.log"),
      nmpcd(nmpcd_argv_after_robot(cfg), dir + "/nmpcd.log") {}

}  // namespace nmpc::it
