#include "daemon/telemetry.hpp"

#include <spdlog/spdlog.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <string>
#include <stdexcept>

namespace nmpc {

Telemetry::Telemetry(const std::string& path, double max_bytes) : path_(path), max_bytes_(max_bytes) {
  open_file();  // here, so that a bad path fails at start-up
  thread_ = std::thread([this] { run(); });
}

Telemetry::~Telemetry() {
  {
    std::lock_guard<std::mutex> lock(m_);
    stop_ = true;
  }
  cv_.notify_one();
  thread_.join();
  if (f_) std::fclose(f_);
}

void Telemetry::open_file() {
  // An existing file with another header (an older nmpcd) is moved aside, not mixed.
  if (std::FILE* in = std::fopen(path_.c_str(), "r")) {
    char first[512] = "";
    const bool has_line = std::fgets(first, sizeof first, in) != nullptr;
    std::fclose(in);
    if (has_line && std::strcmp(first, kHeader) != 0) {
      // To a name of its own: <csv>.1 may hold this file's rotated rows.
      std::string aside = path_ + ".old-header";
      for (int k = 2; std::FILE* taken = std::fopen(aside.c_str(), "r"); ++k) {
        std::fclose(taken);
        aside = path_ + ".old-header." + std::to_string(k);
      }
      spdlog::warn("telemetry: {} has another header (an older nmpcd): moved to {}", path_, aside);
      std::rename(path_.c_str(), aside.c_str());
    }
  }
  f_ = std::fopen(path_.c_str(), "a");
  if (!f_) throw std::runtime_error(path_ + ": cannot open telemetry file for appending: " + std::strerror(errno));
  std::fseek(f_, 0, SEEK_END);
  size_ = std::ftell(f_);
  if (size_ <= 0) {
    std::fputs(kHeader, f_);
    std::fflush(f_);
    size_ = static_cast<long>(std::strlen(kHeader));
  }
}

void Telemetry::row(const double m[6], const TickResult& r, const char* sent) {
  char b[768];
  std::snprintf(b, sizeof b,
                "%.6f,%.9g,%.9g,%.9g,%.6g,%.6g,%.9g,%.9g,%.9g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%s,%s,%s,%d,%.3f,%.6g,%.3g,%.9g,%.6g,%.6g,%.6g,%d,%d,%d,%.3f,%d\n",
                m[0], m[1], m[2], m[3], m[4], m[5], r.reference.x, r.reference.y, r.reference.theta, r.reference.v,
                r.reference.omega, r.error[0], r.error[1], r.error[2], r.command.v, r.command.omega, sent,
                to_string(r.status), to_string(r.solve.status), r.solve.iterations, 1e3 * r.solve.time_s,
                std::isfinite(r.min_clearance_m) ? r.min_clearance_m : -1.0, r.plan_slack, r.progress_s,
                r.progress_fraction, r.contouring_m, r.lag_m, r.continued_ticks, r.cold ? 1 : 0,
                r.stalled ? 1 : 0, r.stalled_s, r.drive_fault ? 1 : 0);
  {
    std::lock_guard<std::mutex> lock(m_);
    if (queue_.size() >= kMaxQueued) {
      if (dropped_++ == 0) spdlog::warn("telemetry: the disk does not keep up: dropping rows (counted)");
      return;
    }
    queue_.emplace_back(b);
  }
  cv_.notify_one();
}

long Telemetry::dropped() const {
  std::lock_guard<std::mutex> lock(m_);
  return dropped_;
}

void Telemetry::run() {
  std::unique_lock<std::mutex> lock(m_);
  for (;;) {
    cv_.wait(lock, [&] { return stop_ || !queue_.empty(); });
    if (queue_.empty() && stop_) return;
    std::deque<std::string> rows;
    rows.swap(queue_);
    lock.unlock();
    for (const std::string& line : rows) {
      if (!f_) break;
      if (max_bytes_ > 0 && size_ + static_cast<long>(line.size()) > max_bytes_) {
        std::fclose(f_);
        f_ = nullptr;
        std::rename(path_.c_str(), (path_ + ".1").c_str());  // replaces the older one
        try {
          open_file();
        } catch (const std::exception& e) {
          spdlog::error("telemetry: {}: no more rows", e.what());
          break;
        }
      }
      std::fputs(line.c_str(), f_);
      size_ += static_cast<long>(line.size());
    }
    if (f_) std::fflush(f_);  // a crash must not lose the rows before it
    lock.lock();
  }
}

}  // namespace nmpc
