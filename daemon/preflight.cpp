#include "daemon/preflight.hpp"

#include "daemon/persist.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <boost/asio.hpp>

#include <cerrno>
#include <cstring>
#include <set>

namespace nmpc {

namespace {

std::string user_name() {
  const passwd* pw = ::getpwuid(::geteuid());
  return pw && pw->pw_name ? pw->pw_name : std::to_string(::geteuid());
}

bool is_dir(const std::string& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

// A file nmpcd appends to (telemetry) or replaces through <path>.tmp and a
// rename (state file): its folder must exist (or be creatable) and be writable,
// and the file itself, when it exists, writable and not a folder.
std::string check_file(const std::string& key, const std::string& path, Preflight mode,
                       std::set<std::string>& created, std::vector<std::string>* notes) {
  const std::string dir = folder_of(path);
  if (created.count(dir)) return "";  // created (or said) for the file before
  const std::string fix_dir = "sudo install -d -o " + user_name() + " " + dir;
  const std::string what = key + " " + path + ": ";
  if (!is_dir(dir)) {
    const std::string parent = folder_of(dir);
    if (::access(dir.c_str(), F_OK) == 0)
      return what + dir + " is not a folder";
    if (!is_dir(parent))
      return what + "folder " + dir + " does not exist, nor its parent " + parent + " (create it: " + fix_dir +
             ", or set " + key + " to a path in a folder that exists)";
    if (::access(parent.c_str(), W_OK | X_OK) != 0)
      return what + "folder " + dir + " does not exist and cannot be created in " + parent + " (" +
             std::strerror(errno) + "): run `" + fix_dir + "` first, or set " + key + " to a folder you can write";
    if (mode == Preflight::Start && ::mkdir(dir.c_str(), 0755) != 0 && errno != EEXIST)
      return what + "cannot create folder " + dir + ": " + std::strerror(errno) + " (run `" + fix_dir + "` first)";
    created.insert(dir);
    if (notes) notes->push_back(mode == Preflight::Start ? "created folder " + dir + " for " + key
                                                          : "folder " + dir + " (for " + key + ") is created at start");
    return "";
  }
  if (::access(dir.c_str(), W_OK | X_OK) != 0)
    return what + "folder " + dir + " is not writable (" + std::strerror(errno) + "): run `sudo chown " +
           user_name() + " " + dir + "`, or set " + key + " to a folder you can write";
  if (::access(path.c_str(), F_OK) == 0) {
    if (is_dir(path)) return what + "is a folder, not a file";
    if (::access(path.c_str(), W_OK) != 0)
      return what + "exists and is not writable (" + std::strerror(errno) + "): run `sudo chown " + user_name() + " " +
             path + "`";
  }
  return "";
}

// Binds host:port as the control server would (SO_REUSEADDR), and releases it.
std::string check_bind(const std::string& key, const std::string& host, int port) {
  namespace asio = boost::asio;
  const std::string where = key + " " + host + ":" + std::to_string(port) + ": ";
  boost::system::error_code ec;
  const asio::ip::address a = asio::ip::make_address(host, ec);
  if (ec) return where + "not an IP address: " + ec.message();
  asio::io_context io;
  asio::ip::tcp::acceptor acc(io);
  const asio::ip::tcp::endpoint ep(a, static_cast<unsigned short>(port));
  if (acc.open(ep.protocol(), ec)) return where + "cannot open a socket: " + ec.message();
  acc.set_option(asio::ip::tcp::acceptor::reuse_address(true), ec);
  if (acc.bind(ep, ec)) {
    std::string why = ec.message();
    if (ec == asio::error::address_in_use)
      why += " (another nmpcd, or another program, listens there: `ss -ltnp 'sport = :" + std::to_string(port) + "'`)";
    else if (ec == asio::error::access_denied)
      why += " (a port below 1024 needs root or CAP_NET_BIND_SERVICE)";
    return where + "cannot be bound: " + why;
  }
  acc.close(ec);
  return "";
}

}  // namespace

std::vector<std::string> preflight(const config::Config& c, Preflight mode, std::vector<std::string>* notes) {
  std::vector<std::string> problems;
  std::set<std::string> created;
  auto add = [&](const std::string& p) {
    if (!p.empty()) problems.push_back(p);
  };
  // A folder is said once (the state file lies beside the telemetry by default).
  if (!c.telemetry_csv.empty()) {
    const std::string p = check_file("telemetry.csv", c.telemetry_csv, mode, created, notes);
    add(p);
    const std::string dir = folder_of(c.telemetry_csv);
    if (p.find("folder " + dir) != std::string::npos) created.insert(dir);
  }
  if (!c.telemetry_mcap.empty()) {
    const std::string p = check_file("telemetry.mcap", c.telemetry_mcap, mode, created, notes);
    add(p);
    const std::string dir = folder_of(c.telemetry_mcap);
    if (p.find("folder " + dir) != std::string::npos) created.insert(dir);
  }
  if (!c.state_file.empty()) add(check_file("state_file", c.state_file, mode, created, notes));
  add(check_bind("control.host:control.port", c.control.host, c.control.port));
  if (c.viewer.port != 0) add(check_bind("viewer.host:viewer.port", c.viewer.host, c.viewer.port));
  return problems;
}

}  // namespace nmpc
