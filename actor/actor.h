// An actor process (`locus-actor`, SPEC section 4): it waits for weights on locus/weights (they
// carry the run's config, so an actor needs only the DDS domain to join), runs a batch of
// environments with that policy through the same RolloutWorker as the serial learner, and
// publishes each rollout as a trajectory chunk; it picks up new weights between chunks. In sync
// mode it sends one chunk per policy version and waits for the next; in async mode it never
// waits. A heartbeat thread publishes its progress. A learner that goes away and comes back
// (resumed from its checkpoint) is followed: any new weights sample is the learner's current
// policy. A secured actor over TCP that has met no learner for a while makes a new DDS
// participant, in case discovery has left its old one unmatched for good
// (ActorTransport::Rejoin).
#pragma once

#include <atomic>
#include <cstdint>
#include <string>

#include "common/status.h"
#include "idl/dds.h"

namespace locus::actor {

inline constexpr double kDefaultRejoinAfterS = 10.0;

struct ActorOptions {
  dds::TransportOptions transport;
  int64_t actor_id = -1;     // < 0: derived from the host name and pid
  int envs = 0;              // environments; 0: the run's ppo.num_envs
  int64_t incarnation = -1;  // seeds the environments with the actor id; < 0: random
  int threads = 1;           // NN kernel threads
  int64_t max_chunks = 0;    // > 0: exit after sending this many chunks
  // The actor makes a new DDS participant (ActorTransport::Rejoin) when it has been without a
  // learner for this long: no weights came yet, or the link was down (ActorTransport::LinkUp).
  // 0: never; < 0: kDefaultRejoinAfterS with --security over locus_tcp, where Fast DDS 2.9.1
  // can lose an actor for good, and never otherwise (over UDP with a discovery server a new
  // participant took as long as the old one to be discovered, about 10 s, and one made while
  // a link was cut met the learner only at the next rejoin, while the old one was back as
  // soon as the link healed).
  double rejoin_after_s = -1.0;
  const std::atomic<bool>* stop = nullptr;
};

struct ActorResult {
  int64_t chunks_sent = 0;
  int64_t env_steps = 0;
  int64_t chunks_preempted = 0;  // sync: abandoned when newer weights came during them
};

StatusOr<ActorResult> RunActor(const ActorOptions& options);

}  // namespace locus::actor
