#include "daemon/telemetry.hpp"

#include "daemon/foxglove.hpp"

#include <spdlog/spdlog.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <string>
#include <stdexcept>

namespace nmpc {

Telemetry::Telemetry(const std::string& path, double max_bytes, const std::string& mcap_path)
    : path_(path), max_bytes_(max_bytes), mcap_path_(mcap_path) {
  if (!path_.empty()) open_file();  // here, so that a bad path fails at start-up
  if (!mcap_path_.empty()) open_mcap();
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
  close_mcap();
}

void Telemetry::open_mcap() {
  if (std::FILE* old = std::fopen(mcap_path_.c_str(), "r")) {  // a recording of an earlier run: kept once
    std::fclose(old);
    std::rename(mcap_path_.c_str(), (mcap_path_ + ".1").c_str());
  }
  mcap_file_ = std::fopen(mcap_path_.c_str(), "wb");
  if (!mcap_file_)
    throw std::runtime_error(mcap_path_ + ": cannot open the MCAP recording for writing: " + std::strerror(errno));
  mcap_ = std::make_unique<McapWriter>(mcap_file_);
  const std::uint16_t scene = mcap_->add_schema("foxglove.SceneUpdate", "jsonschema", foxglove::scene_update_schema());
  const std::uint16_t pose = mcap_->add_schema("foxglove.PoseInFrame", "jsonschema", foxglove::pose_in_frame_schema());
  const std::uint16_t tick = mcap_->add_schema("nmpcd.Tick", "jsonschema", foxglove::tick_record_schema());
  scene_ch_ = mcap_->add_channel(scene, "/nmpcd/scene", "json");
  pose_ch_ = mcap_->add_channel(pose, "/nmpcd/pose", "json");
  tick_ch_ = mcap_->add_channel(tick, "/nmpcd/tick", "json");
}

void Telemetry::close_mcap() {
  if (!mcap_) return;
  mcap_->finish();
  mcap_.reset();
  std::fclose(mcap_file_);
  mcap_file_ = nullptr;
}

// Writer side: the tick's three messages, at its controller time.
void Telemetry::record(const TickFrame& f) {
  if (!mcap_) return;
  if (max_bytes_ > 0 && static_cast<double>(mcap_->bytes()) > max_bytes_) {
    close_mcap();
    try {
      open_mcap();
    } catch (const std::exception& e) {
      spdlog::error("telemetry: {}: no more recording", e.what());
      return;
    }
  }
  const std::uint64_t t = foxglove::log_time_ns(f);
  mcap_->message(scene_ch_, t, foxglove::scene_update(f));
  mcap_->message(pose_ch_, t, foxglove::pose_in_frame(f));
  mcap_->message(tick_ch_, t, foxglove::tick_record(f));
  if (mcap_->failed()) {
    spdlog::error("telemetry: {}: a write failed (disk full?): no more recording", mcap_path_);
    mcap_.reset();
    std::fclose(mcap_file_);
    mcap_file_ = nullptr;
  }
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

std::string Telemetry::format_row(const double m[6], const TickResult& r, const char* sent) {
  char b[768];
  std::snprintf(b, sizeof b,
                "%.6f,%.9g,%.9g,%.9g,%.6g,%.6g,%.9g,%.9g,%.9g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%s,%s,%s,%d,%.3f,%.6g,%.3g,%.9g,%.6g,%.6g,%.6g,%d,%d,%d,%.3f,%d\n",
                m[0], m[1], m[2], m[3], m[4], m[5], r.reference.x, r.reference.y, r.reference.theta, r.reference.v,
                r.reference.omega, r.error[0], r.error[1], r.error[2], r.command.v, r.command.omega, sent,
                to_string(r.status), to_string(r.solve.status), r.solve.iterations, 1e3 * r.solve.time_s,
                std::isfinite(r.min_clearance_m) ? r.min_clearance_m : -1.0, r.plan_slack, r.progress_s,
                r.progress_fraction, r.contouring_m, r.lag_m, r.continued_ticks, r.cold ? 1 : 0,
                r.stalled ? 1 : 0, r.stalled_s, r.drive_fault ? 1 : 0);
  return b;
}

void Telemetry::row(const double m[6], const TickResult& r, const char* sent) { write(format_row(m, r, sent), nullptr); }

void Telemetry::write(std::string line, FramePtr frame) {
  {
    std::lock_guard<std::mutex> lock(m_);
    if (queue_.size() >= kMaxQueued) {
      if (dropped_++ == 0) spdlog::warn("telemetry: the disk does not keep up: dropping rows (counted)");
      return;
    }
    queue_.push_back({std::move(line), std::move(frame)});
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
    std::deque<Item> rows;
    rows.swap(queue_);
    long failed_rows = 0;
    lock.unlock();
    for (const Item& item : rows) {
      if (item.frame) record(*item.frame);
      const std::string& line = item.line;
      if (!f_) continue;
      if (max_bytes_ > 0 && size_ + static_cast<long>(line.size()) > max_bytes_) {
        std::fclose(f_);
        f_ = nullptr;
        std::rename(path_.c_str(), (path_ + ".1").c_str());  // replaces the older one
        try {
          open_file();
        } catch (const std::exception& e) {
          spdlog::error("telemetry: {}: no more rows", e.what());
          continue;
        }
      }
      if (std::fputs(line.c_str(), f_) < 0) failed_rows += 1;
      size_ += static_cast<long>(line.size());
    }
    // A crash must not lose the rows before it; a full disk fails here (the fputs only buffered).
    const bool flushed = !f_ || std::fflush(f_) == 0;
    if (!flushed && failed_rows == 0) failed_rows = static_cast<long>(rows.size());
    if (failed_rows > 0 && !write_failing_)
      spdlog::error("telemetry: writing {} failed ({}): rows are lost until it works again (counted as dropped)", path_,
                    std::strerror(errno));
    else if (failed_rows == 0 && write_failing_)
      spdlog::info("telemetry: writing {} works again", path_);
    write_failing_ = failed_rows > 0;
    lock.lock();
    dropped_ += failed_rows;
    failed_rows = 0;
  }
}

}  // namespace nmpc
