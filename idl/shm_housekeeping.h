// Shared-memory housekeeping for the SHM-only participant profile (Fast DDS 2.9).
//
// A process that dies without closing its participant (SIGKILL, a crash) leaves two things in
// /dev/shm: its data segment (`fastrtps_<16 hex digits>`, segment_size bytes, 64 MiB with
// locus_profiles.xml, held in RAM until removed) and the ports it listened on
// (`fastrtps_port<N>`). A process that restarts with the same participant id listens on the
// same port numbers, and Fast DDS 2.9 may leave a peer writing into the dead incarnation's copy
// of such a port: the restarted actor then never receives the weights (locus-bench soak found
// it; docs/DISTRIBUTED.md, "Soak"). So every SHM participant takes an id whose ports no process
// has used, and first removes the segments of dead processes.
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include <fastdds/rtps/common/Locator.h>

namespace locus::dds {

inline constexpr const char* kShmDir = "/dev/shm";

// The unicast ports (metatraffic, user data) of participant `participant_id` on `domain`, as
// RTPS numbers them: 7400 + 250 domain + 10 + 2 id, and one more. Fast DDS names its SHM ports
// after them.
std::array<int, 2> ShmUnicastPorts(int domain, int participant_id);

// The port every SHM participant of `domain` listens on for discovery (RTPS's multicast
// metatraffic port, 7400 + 250 domain), shared by all of them.
int ShmDiscoveryPort(int domain);

// The 16-bit host id Fast DDS 2.9 writes into its SHM locators (bytes 1 and 2 of the address):
// the MD5 of this host's IPv4 addresses folded to 16 bits (its utils/Host.hpp). A locator
// with another host id is taken for another host's and never used.
uint16_t ShmHostId();

// The initial peers of a participant that announces itself both on the domain's shared
// discovery port (as it would without peers) and straight to `peer_port`, another SHM
// participant's discovery port on this host: Fast DDS's SHM locators ('M' or 'U', then the host
// id).
std::array<eprosima::fastrtps::rtps::Locator_t, 2> ShmPeerLocators(int domain, int peer_port);

// The metatraffic (discovery) unicast ports of the SHM participants of `domain` alive now,
// ascending: Fast DDS opens a participant's own unicast ports exclusively and holds the port's
// `fastrtps_port<N>_el` lock while the participant lives, so a held lock is a live peer.
std::vector<int> LiveShmDiscoveryPorts(int domain, const std::string& shm_dir = kShmDir);

// The lowest participant id whose unicast ports have no `fastrtps_port<N>` file in `shm_dir`
// (no process, live or dead, has listened on them), or -1 when every id whose ports fit in 16
// bits is taken.
int UnusedShmParticipantId(int domain, const std::string& shm_dir = kShmDir);

struct ShmCleanup {
  int segments = 0;    // dead processes' segments removed
  uint64_t bytes = 0;  // their size
};

// Removes each Fast DDS data segment of `shm_dir` whose owner is dead: a `fastrtps_<16 hex>`
// file whose `_el` lock file no process holds (flock, as `fastdds shm clean` tests it) and that
// is at least `min_age` old (a segment being created is not yet locked). Ports are left alone:
// live processes may still hold them open.
ShmCleanup RemoveDeadShmSegments(const std::string& shm_dir = kShmDir,
                                 std::chrono::seconds min_age = std::chrono::seconds(10));

}  // namespace locus::dds
