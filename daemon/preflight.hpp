// What nmpcd needs of the machine to start, beyond a valid config: the files
// it writes (telemetry.csv, state_file) and the port it binds (control API).
// The robot link is a client (it connects, with backoff, to a bridge that may
// start later) and the log goes to stdout / stderr (journald under systemd):
// neither has anything to check before start.
//
// `nmpcd --check-config` runs it without touching the disk; `nmpcd --config`
// runs it before anything else, creating a missing folder of a written file
// when its parent exists and the process may write there (e.g. /var/lib/nmpcd
// as root). Each problem is one line naming the key, the path or address, why,
// and the command that fixes it where there is one.
#pragma once

#include <string>
#include <vector>

#include "config/config.hpp"

namespace nmpc {

enum class Preflight { Check, Start };

// The problems ("" free); empty: start-up will not fail on the machine.
// notes: what Start would do that Check did not (a folder it creates).
std::vector<std::string> preflight(const config::Config& c, Preflight mode, std::vector<std::string>* notes = nullptr);

}  // namespace nmpc
