// What nmpcd must not forget across a crash and a restart: an operator stop
// (the robot gets STOP operator until resume) and a task set over the control
// API. One small JSON file, replaced atomically:
//   {"version": 1, "operator_stop": true, "task": {...} | null, "config_task": {...}}
// task null: the config file's task. config_task: the config file's task when
// this was written; a config whose task changed since wins over the saved task
// (as a reload whose file changed the task does).
#pragma once

#include <nlohmann/json.hpp>

#include <optional>
#include <stdexcept>
#include <string>

#include "config/config.hpp"

namespace nmpc {

struct StateFileError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct SavedState {
  bool operator_stop = false;
  std::optional<config::TaskConfig> task;  // none: the config's
  nlohmann::json config_task;              // the config's task when it was saved
};

// A missing file is the empty state (first start). A file that cannot be read,
// is not the JSON above, or holds an invalid task throws StateFileError naming
// the file and what is wrong. base_dir resolves a relative trajectory file.
SavedState load_state(const std::string& path, const std::string& base_dir);

// Writes path.tmp, fsyncs it, renames it over path and fsyncs the folder: after
// a crash at any point the file holds the old state or the new one, whole.
// task: the task as the control API reports it, or null. Throws StateFileError.
void save_state(const std::string& path, bool operator_stop, const nlohmann::json& task,
                const nlohmann::json& config_task);

// The folder a file path is in ("." for a bare name, "/" for a file at the root).
std::string folder_of(const std::string& path);

}  // namespace nmpc
