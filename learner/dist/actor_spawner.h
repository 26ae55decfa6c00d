// Local actor processes for `locus-learner --spawn-actors K`: starts K `locus-actor` processes
// (actor ids 0..K-1), restarts any that die, and stops them all at the end. Each one's output
// goes to RUN_DIR/actors/actor-<id>.log; a child gets SIGTERM if the learner dies.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "common/status.h"

namespace locus::learner {

class ActorSpawner {
 public:
  // `args` are passed to every actor, followed by --actor-id I --incarnation N.
  ActorSpawner(std::string binary, std::vector<std::string> args, int count, std::string log_dir);
  ~ActorSpawner();

  Status Start();
  struct Event {
    uint32_t actor_id;
    pid_t old_pid, new_pid;  // new_pid 0: not restarted yet (backing off)
    std::string how;         // "exit status 1", "signal 9"
  };
  // Reaps dead actors and (re)starts those due; returns what happened since the last call.
  std::vector<Event> Poll();
  void StopAll();
  pid_t pid(int i) const { return slots_[i].pid; }
  int count() const { return static_cast<int>(slots_.size()); }

 private:
  struct Slot {
    pid_t pid = 0;
    int incarnation = 0;
    std::chrono::steady_clock::time_point started, restart_at;
    double backoff_s = 0.0;
  };
  StatusOr<pid_t> Spawn(int i);

  std::string binary_, log_dir_;
  std::vector<std::string> args_;
  std::vector<Slot> slots_;
};

}  // namespace locus::learner
