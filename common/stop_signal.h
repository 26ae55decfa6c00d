// The stop request of the locus programs: the first SIGINT or SIGTERM sets the flag (the program
// finishes cleanly: a checkpoint, a last log line); a second one kills as usual.
#pragma once

#include <atomic>

namespace locus {

// Installs the handlers (idempotent) and returns the flag they set.
const std::atomic<bool>& InstallStopSignals();

}  // namespace locus
