// The stop request of the locus programs: the first SIGINT, SIGTERM or SIGUSR1 sets the flag (the
// program finishes cleanly: a checkpoint, a last log line); a second one kills as usual.
// SIGUSR1 is there for learner ranks under Open MPI: mpirun passes SIGUSR1 on to every rank at
// once, while on SIGTERM it sends SIGCONT, waits odls_base_sigkill_timeout (1 s), sends SIGTERM,
// waits as long again and kills, which leaves a rank one second to write its last checkpoint.
#pragma once

#include <atomic>

namespace locus {

// Installs the handlers (once; later calls return the same flag) and returns the flag they set.
// The signals are taken by a thread of their own: the calling thread and the threads it starts
// afterwards block them, and so do the children it forks (a child that execs must unblock them,
// as learner::ActorSpawner does).
const std::atomic<bool>& InstallStopSignals();

}  // namespace locus
