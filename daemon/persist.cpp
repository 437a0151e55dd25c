#include "daemon/persist.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

namespace nmpc {

namespace {


[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw StateFileError("state file " + path + ": " + what);
}

[[noreturn]] void fail_errno(const std::string& path, const std::string& what) {
  fail(path, what + ": " + std::strerror(errno));
}

}  // namespace

SavedState load_state(const std::string& path, const std::string& base_dir) {
  SavedState s;
  std::ifstream in(path);
  if (!in) {
    if (::access(path.c_str(), F_OK) != 0 && errno == ENOENT) return s;  // first start
    fail_errno(path, "cannot be read");
  }
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string fix = " (remove it to start without the saved operator stop and task)";
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ss.str());
  } catch (const nlohmann::json::exception& e) {
    fail(path, std::string("not valid JSON: ") + e.what() + fix);
  }
  if (!j.is_object() || j.value("version", 0) != 1 || !j.contains("operator_stop") || !j["operator_stop"].is_boolean() ||
      !j.contains("task"))
    fail(path, "expected {\"version\": 1, \"operator_stop\": true|false, \"task\": {...}|null}" + fix);
  s.operator_stop = j["operator_stop"].get<bool>();
  s.config_task = j.value("config_task", nlohmann::json());
  if (!j["task"].is_null()) {
    try {
      s.task = config::parse_task(j["task"], "state file " + path, base_dir);
    } catch (const config::ConfigError& e) {
      throw StateFileError(e.what() + fix);
    }
  }
  return s;
}

void save_state(const std::string& path, bool operator_stop, const nlohmann::json& task,
                const nlohmann::json& config_task) {
  const std::string text =
      nlohmann::json{{"version", 1}, {"operator_stop", operator_stop}, {"task", task}, {"config_task", config_task}}
          .dump() +
      "\n";
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail_errno(tmp, "cannot be created");
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int e = errno;
      ::close(fd);
      errno = e;
      fail_errno(tmp, "write failed");
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0) {
    const int e = errno;
    ::close(fd);
    errno = e;
    fail_errno(tmp, "fsync failed");
  }
  if (::close(fd) != 0) fail_errno(tmp, "close failed");
  if (::rename(tmp.c_str(), path.c_str()) != 0) fail_errno(path, "rename from " + tmp + " failed");
  // The rename itself reaches the disk only with the folder's entry.
  const int dir = ::open(folder_of(path).c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir >= 0) {
    ::fsync(dir);
    ::close(dir);
  }
}

std::string folder_of(const std::string& path) {
  const auto slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}

}  // namespace nmpc
