// The DDS plumbing every locus process shares: one participant per process, created from the XML
// profiles in deploy/dds/locus_profiles.xml (transports and every topic's QoS are defined there,
// once, except the TCP transport, which is built in code from the flags: AddTcpTransport in
// dds.cc), typed topics, and endpoints by profile name. Role classes build on it and are the
// only other code that calls Fast DDS: learner/dist/learner_transport.h, actor/actor_transport.h,
// the live agent's reader wait (actor/agent.cc) and the monitor's (learner/monitor/
// monitor_transport.h); the layering check keeps Fast DDS out of env/, common/ and the other
// learner libraries.
#pragma once

#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include <fastcdr/exceptions/Exception.h>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantListener.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>

#include "common/status.h"
#include "idl/shm_housekeeping.h"

namespace locus::dds {

namespace fdds = eprosima::fastdds::dds;

// Profile names in the XML file.
inline constexpr const char* kShmProfile =
    "locus_shm";  // one host: shared memory only, 64 MiB segment
inline constexpr const char* kUdpProfile = "locus_udp";  // several hosts: UDPv4 only, 4 MiB buffers
inline constexpr const char* kTcpProfile = "locus_tcp";  // several hosts: TCPv4 (tcp_* below)
inline constexpr const char* kWeightsWriterProfile = "locus_weights_writer";
inline constexpr const char* kWeightsReaderProfile = "locus_weights_reader";
inline constexpr const char* kTrajectoryWriterProfile = "locus_trajectory_writer";
inline constexpr const char* kTrajectoryReaderProfile = "locus_trajectory_reader";
inline constexpr const char* kHeartbeatWriterProfile = "locus_heartbeat_writer";
inline constexpr const char* kHeartbeatReaderProfile = "locus_heartbeat_reader";
inline constexpr const char* kStatusWriterProfile = "locus_status_writer";
inline constexpr const char* kStatusReaderProfile = "locus_status_reader";
// locus-monitor's status reader: as kStatusReaderProfile, deep enough for many runs' learners.
inline constexpr const char* kMonitorStatusReaderProfile = "locus_monitor_status_reader";
inline constexpr const char* kAgentWriterProfile =
    "locus_agent_writer";  // observations and actions
inline constexpr const char* kAgentReaderProfile = "locus_agent_reader";

struct TransportOptions {
  int domain = 0;
  std::string profiles_file;  // empty: DefaultProfilesFile()
  std::string participant_profile = kShmProfile;
  // "IP:PORT" of a Fast DDS discovery server (`fastdds discovery -i 0 -l IP -p PORT`): the
  // participant becomes its client (no multicast discovery). Use with the UDP profile.
  std::string discovery_server;
  // With the TCP profile: the port this process listens on (the learner, or serve-weights), and
  // the IP:PORT of the listeners it connects to (actors, agents). At least one of the two.
  int tcp_listen_port = 0;
  std::vector<std::string> tcp_peers;
  std::string name = "locus";
  // DDS Security (deploy/security/make-certs.sh DIR): the directory and this process's role
  // (learner, actor, agent, controller, weight_server, monitor), whose ROLE.cert.pem and
  // ROLE.key.pem it authenticates with. Empty: no security.
  std::string security_dir;
  std::string security_role;
  // The run's name: the DDS partition of the run's topics (idl::IsRunTopic). Empty: the default
  // partition until JoinRun (an actor or agent that looks for its run: DiscoveredRuns).
  std::string run;
  // With the SHM profile: the discovery (metatraffic unicast) port of a participant on this host
  // that this one also announces itself to, beside the domain's shared discovery port. The
  // learner passes its own to the actors it spawns (Participant::shm_discovery_port), so that
  // they meet it even when the shared port has been made anew (idl/shm_housekeeping.h). 0: none.
  int shm_peer_port = 0;
  // With the SHM profile: this participant's segment, where the samples it writes wait for
  // their readers, instead of the profile's 64 MiB (Fast DDS fills a segment when it makes it,
  // so every participant's segment is memory held; docs/DISTRIBUTED.md, "Scale"). Its largest
  // message becomes at most a quarter of it (a larger sample goes in fragments). 0: the
  // profile's.
  int64_t shm_segment_bytes = 0;
};

// The ports a UDP participant tries before it gives up (Fast DDS: 100): the participants one
// host can hold.
inline constexpr uint32_t kPortMutationTries = 1000;

// Shared-memory participants on a domain from which a new one warns that simple discovery
// will not keep up.
inline constexpr size_t kShmSimpleDiscoveryWarnAt = 96;

// The segments of the roles that write little: an actor (a chunk in flight, in fragments of at
// most 4 MiB, and heartbeats) and a live agent (its actions).
inline constexpr int64_t kActorShmSegmentBytes = int64_t{16} << 20;
inline constexpr int64_t kAgentShmSegmentBytes = int64_t{2} << 20;

// A run name is 1-64 of [A-Za-z0-9._-] (no partition wildcards). The error names `what`.
Status CheckRunName(std::string_view name, std::string_view what);
// `text` (a run directory's name, a model file's) made into a run name.
std::string RunNameFrom(std::string_view text);

// With options.security_dir: checks that every file the security plugins read is there and
// fits, before any participant is made: the identity CA, the role's certificate (signed by that
// CA, valid now) and its key (the certificate's), the permissions CA and the two signed
// documents. The error names the file. OK without security.
Status CheckSecurity(const TransportOptions& options);

// $LOCUS_DDS_PROFILES when set, else the file in the source tree this binary was built from.
std::string DefaultProfilesFile();

// Checks everything Participant::Create would, short of creating it (the domain aside): the
// profiles file loads, the participant profile exists, the discovery server parses.
Status CheckTransportOptions(const TransportOptions& options);

// The generated type support of `PubSubType`, with a decoder that refuses malformed bytes
// instead of throwing. fastddsgen 2.9's deserialize catches only NotEnoughMemoryException, so a
// sample with a bad encapsulation byte, or a boolean that is neither 0 nor 1, threw
// fastcdr's BadParamException out of DataReader::take into the caller (found by
// tests/fuzz/fuzz_chunk and fuzz_agent: a hostile sample would have killed the learner or an
// agent). Every topic of Participant::Topic uses it.
template <typename PubSubType>
class SafeType : public PubSubType {
 public:
  bool deserialize(eprosima::fastrtps::rtps::SerializedPayload_t* payload, void* data) override {
    try {
      return PubSubType::deserialize(payload, data);
    } catch (const eprosima::fastcdr::exception::Exception&) {
      return false;
    }
  }
};

class Participant {
 public:
  static StatusOr<std::unique_ptr<Participant>> Create(const TransportOptions& options);
  ~Participant();
  Participant(const Participant&) = delete;
  Participant& operator=(const Participant&) = delete;

  // The topic `name` of type `PubSubType` (registered on first use), decoded by SafeType.
  template <typename PubSubType>
  StatusOr<fdds::Topic*> Topic(const std::string& name) {
    return TopicOf(name, fdds::TypeSupport(new SafeType<PubSubType>()));
  }
  StatusOr<fdds::DataWriter*> Writer(fdds::Topic* topic, const char* profile);
  StatusOr<fdds::DataReader*> Reader(fdds::Topic* topic, const char* profile);
  // The topic and an endpoint on it, in one step.
  template <typename PubSubType>
  StatusOr<fdds::DataWriter*> WriterOn(const std::string& topic, const char* profile) {
    auto t = Topic<PubSubType>(topic);
    if (!t.ok()) return t.status();
    return Writer(*t, profile);
  }
  template <typename PubSubType>
  StatusOr<fdds::DataReader*> ReaderOn(const std::string& topic, const char* profile) {
    auto t = Topic<PubSubType>(topic);
    if (!t.ok()) return t.status();
    return Reader(*t, profile);
  }
  fdds::DomainParticipant* get() { return participant_; }
  const TransportOptions& options() const { return options_; }
  // With the SHM-only profile: the port this participant takes discovery traffic on (its
  // metatraffic unicast port, which only it listens on); 0 otherwise.
  int shm_discovery_port() const { return shm_discovery_port_; }

  // The runs whose weights writers this participant has discovered on the domain (their
  // partitions), whether or not it has joined one.
  std::set<std::string> DiscoveredRuns() const;
  // Puts the run topics' endpoints, made before or after, in the partition of run `name`.
  Status JoinRun(const std::string& name);
  // Puts the run topics' readers in every run's partition (the wildcard "*"), for a monitor of
  // the whole domain; the participant then joins no run.
  Status WatchAllRuns();
  // For a participant made without a run (an actor or agent not told --run): true once it has
  // joined one. It decides once a run has been known for a second and discovery has settled:
  // every participant it has discovered has had its writers announced (so that a learner whose
  // participant is known but whose weights writer is still in flight is not missed), or 10 s
  // have passed (a participant with no writers of its own, a monitor, holds nothing up for
  // longer). False while undecided; the only run joined; an error naming them all when there
  // are several.
  StatusOr<bool> TryJoinTheOnlyRun();
  bool joined() const { return !options_.run.empty(); }

 private:
  // Collects the partitions of the domain's weights writers from discovery.
  class Listener : public fdds::DomainParticipantListener {
   public:
    void on_participant_discovery(
        fdds::DomainParticipant* participant,
        eprosima::fastrtps::rtps::ParticipantDiscoveryInfo&& info) override;
    void on_publisher_discovery(fdds::DomainParticipant* participant,
                                eprosima::fastrtps::rtps::WriterDiscoveryInfo&& info) override;
    std::set<std::string> Runs() const;
    // Every discovered participant has had at least one writer announced.
    bool EndpointsSettled() const;

   private:
    mutable std::mutex mu_;
    std::map<std::string, std::vector<std::string>> weights_writers_;  // GUID -> partitions
    std::set<std::string> participants_;               // GUID prefixes of remote participants
    std::set<std::string> participants_with_writers_;  // ... of which a writer was discovered
  };

  Participant() = default;
  StatusOr<fdds::Topic*> TopicOf(const std::string& name, fdds::TypeSupport type);

  TransportOptions options_;
  int shm_discovery_port_ = 0;
  Listener listener_;
  fdds::DomainParticipant* participant_ = nullptr;
  // The run's topics (in its partition) and the others (the default partition).
  fdds::Publisher* run_publisher_ = nullptr;
  fdds::Subscriber* run_subscriber_ = nullptr;
  fdds::Publisher* publisher_ = nullptr;
  fdds::Subscriber* subscriber_ = nullptr;
  std::map<std::string, fdds::Topic*> topics_;
  std::chrono::steady_clock::time_point first_run_seen_{};
};

// Polls `done` every few milliseconds until it holds (true) or `timeout` passes (false): the
// way to wait on DDS matching and other conditions with a deadline.
bool WaitUntil(const std::function<bool()>& done, std::chrono::duration<double> timeout);

// Matched peers of an endpoint.
int MatchedReaders(fdds::DataWriter* writer);
int MatchedWriters(fdds::DataReader* reader);

}  // namespace locus::dds
