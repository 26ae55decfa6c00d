// The stop request of the locus programs: the first SIGINT, SIGTERM or SIGUSR1 sets the flag (the
// program finishes cleanly: a checkpoint, a last log line); a second one kills as usual.
// SIGUSR1 is there for learner ranks under Open MPI: mpirun passes SIGUSR1 on to every rank at
// once, while on SIGTERM it sends SIGCONT, waits odls_base_sigkill_timeout (1 s), sends SIGTERM,
// waits as long again and kills, which leaves a rank one second to write its last checkpoint.
#pragma once

#include <atomic>

namespace locus {

// Installs the handlers (idempotent) and returns the flag they set.
const std::atomic<bool>& InstallStopSignals();

}  // namespace locus
