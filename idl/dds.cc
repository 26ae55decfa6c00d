#include "idl/dds.h"

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/rtps/attributes/ServerAttributes.h>
#include <fastdds/rtps/transport/TCPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>
#include <fastdds/rtps/writer/WriterDiscoveryInfo.h>
#include <fastrtps/utils/IPLocator.h>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <openssl/pem.h>
#include <openssl/x509.h>
#include <spdlog/spdlog.h>

#include "idl/shm_housekeeping.h"
#include "idl/topics.h"

#ifndef LOCUS_DDS_PROFILES_DEFAULT
#define LOCUS_DDS_PROFILES_DEFAULT ""
#endif

namespace locus::dds {
namespace {

// The fixed GUID prefix of discovery server 0 (`fastdds discovery -i 0`).
constexpr const char* kServerPrefix = "44.53.00.5f.45.50.52.4f.53.49.4d.41";

Status LoadProfiles(const std::string& path) {
  static std::mutex mu;
  static std::set<std::string> loaded;
  std::lock_guard lock(mu);
  if (loaded.count(path)) return Status::Ok();
  if (fdds::DomainParticipantFactory::get_instance()->load_XML_profiles_file(path) !=
      ReturnCode_t::RETCODE_OK)
    return InvalidArgument(fmt::format(
        "cannot load the DDS profiles {} (missing or not valid Fast DDS XML; set --dds-profiles or "
        "LOCUS_DDS_PROFILES)",
        path));
  loaded.insert(path);
  return Status::Ok();
}

// "IP:PORT" as an IPv4 address and a port 1..65535; `what` names it in the error.
Status ParseAddress(const std::string& address, const std::string& what, std::string* ip,
                    int* port) {
  const auto colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0)
    return InvalidArgument(fmt::format("{} '{}' is not IP:PORT", what, address));
  *ip = address.substr(0, colon);
  *port = 0;
  try {
    size_t used = 0;
    *port = std::stoi(address.substr(colon + 1), &used);
    if (used != address.size() - colon - 1) *port = -1;
  } catch (const std::exception&) {
    *port = -1;
  }
  if (*port <= 0 || *port > 65535)
    return InvalidArgument(fmt::format("{} '{}': port is not 1..65535", what, address));
  if (!eprosima::fastrtps::rtps::IPLocator::isIPv4(*ip))
    return InvalidArgument(fmt::format("{} '{}': '{}' is not an IPv4 address", what, address, *ip));
  return Status::Ok();
}

// The TCP profile's transport: a TCPv4 listener on options.tcp_listen_port (if any) and the
// listeners of options.tcp_peers as initial peers.
Status AddTcpTransport(const TransportOptions& options, fdds::DomainParticipantQos& qos) {
  const bool tcp = options.participant_profile == kTcpProfile;
  if (!tcp && (options.tcp_listen_port != 0 || !options.tcp_peers.empty()))
    return InvalidArgument(
        fmt::format("--tcp-listen and --tcp-peer are for --profile {} (the profile is '{}')",
                    kTcpProfile, options.participant_profile));
  if (!tcp) return Status::Ok();
  if (options.tcp_listen_port == 0 && options.tcp_peers.empty())
    return InvalidArgument(fmt::format(
        "--profile {} needs --tcp-listen PORT (the learner, or serve-weights) or --tcp-peer "
        "IP:PORT (the processes that connect to it)",
        kTcpProfile));
  if (options.tcp_listen_port < 0 || options.tcp_listen_port > 65535)
    return InvalidArgument(
        fmt::format("--tcp-listen {}: not a port 1..65535", options.tcp_listen_port));
  if (!options.discovery_server.empty())
    return InvalidArgument(fmt::format(
        "--discovery-server is for --profile locus_udp; over TCP the peers discover each other "
        "through --tcp-peer"));
  auto descriptor = std::make_shared<eprosima::fastdds::rtps::TCPv4TransportDescriptor>();
  descriptor->sendBufferSize = 4 << 20;
  descriptor->receiveBufferSize = 4 << 20;
  if (options.tcp_listen_port > 0)
    descriptor->add_listener_port(static_cast<uint16_t>(options.tcp_listen_port));
  qos.transport().user_transports.clear();
  qos.transport().user_transports.push_back(descriptor);
  qos.transport().use_builtin_transports = false;
  for (const std::string& peer : options.tcp_peers) {
    std::string ip;
    int port = 0;
    LOCUS_RETURN_IF_ERROR(ParseAddress(peer, "--tcp-peer", &ip, &port));
    eprosima::fastrtps::rtps::Locator_t locator;
    locator.kind = LOCATOR_KIND_TCPv4;
    eprosima::fastrtps::rtps::IPLocator::setIPv4(locator, ip);
    eprosima::fastrtps::rtps::IPLocator::setPhysicalPort(locator, static_cast<uint16_t>(port));
    qos.wire_protocol().builtin.initialPeersList.push_back(locator);
  }
  return Status::Ok();
}

Status ParseServer(const std::string& address,
                   eprosima::fastrtps::rtps::RemoteServerAttributes* server) {
  std::string ip;
  int port = 0;
  LOCUS_RETURN_IF_ERROR(ParseAddress(address, "discovery server", &ip, &port));
  eprosima::fastrtps::rtps::Locator_t locator;
  eprosima::fastrtps::rtps::IPLocator::setIPv4(locator, ip);
  locator.port = static_cast<uint32_t>(port);
  server->ReadguidPrefix(kServerPrefix);
  server->metatrafficUnicastLocatorList.push_back(locator);
  return Status::Ok();
}

using X509Ptr = std::unique_ptr<X509, decltype(&X509_free)>;
using KeyPtr = std::unique_ptr<EVP_PKEY, decltype(&EVP_PKEY_free)>;

// The first PEM object of `path`, read with `read` (PEM_read_X509, PEM_read_PrivateKey); null
// when the file cannot be opened or parsed.
template <typename T>
T* ReadPem(const std::string& path, T* (*read)(std::FILE*, T**, pem_password_cb*, void*)) {
  std::FILE* f = std::fopen(path.c_str(), "r");
  if (f == nullptr) return nullptr;
  T* object = read(f, nullptr, nullptr, nullptr);
  std::fclose(f);
  return object;
}

std::string SecurityFile(const TransportOptions& o, const std::string& name) {
  return (std::filesystem::path(o.security_dir) / name).string();
}

// A certificate that is there, parses and is valid now (and, with `issuer`, signed by it).
StatusOr<X509Ptr> CheckCert(const std::string& path, X509* issuer, const std::string& issuer_path) {
  const std::string hint = " (make it with deploy/security/make-certs.sh)";
  if (!std::filesystem::exists(path))
    return InvalidArgument(fmt::format("security: {} is missing{}", path, hint));
  X509Ptr cert(ReadPem(path, PEM_read_X509), X509_free);
  if (!cert) return InvalidArgument(fmt::format("security: {} is not a PEM certificate", path));
  if (X509_cmp_current_time(X509_get0_notAfter(cert.get())) < 0)
    return InvalidArgument(fmt::format("security: {} has expired{}", path, hint));
  if (X509_cmp_current_time(X509_get0_notBefore(cert.get())) > 0)
    return InvalidArgument(fmt::format("security: {} is not valid yet", path));
  if (issuer != nullptr) {
    EVP_PKEY* ca_key = X509_get0_pubkey(issuer);
    if (ca_key == nullptr || X509_verify(cert.get(), ca_key) != 1)
      return InvalidArgument(fmt::format("security: {} is not signed by {}", path, issuer_path));
  }
  return cert;
}

}  // namespace

Status CheckSecurity(const TransportOptions& o) {
  if (o.security_dir.empty()) return Status::Ok();
  static const std::set<std::string> roles = {"learner",    "actor",         "agent",
                                              "controller", "weight_server", "monitor"};
  if (!roles.count(o.security_role))
    return InvalidArgument(fmt::format("security: unknown role '{}'", o.security_role));
  if (!std::filesystem::is_directory(o.security_dir))
    return InvalidArgument(fmt::format(
        "security: {} is not a directory (make it with deploy/security/make-certs.sh {})",
        o.security_dir, o.security_dir));
  const std::string ca_path = SecurityFile(o, "identity_ca.cert.pem");
  auto ca = CheckCert(ca_path, nullptr, "");
  if (!ca.ok()) return ca.status();
  const std::string cert_path = SecurityFile(o, o.security_role + ".cert.pem");
  auto cert = CheckCert(cert_path, ca->get(), ca_path);
  if (!cert.ok()) return cert.status();
  const std::string key_path = SecurityFile(o, o.security_role + ".key.pem");
  if (!std::filesystem::exists(key_path))
    return InvalidArgument(fmt::format("security: {} is missing", key_path));
  KeyPtr key(ReadPem(key_path, PEM_read_PrivateKey), EVP_PKEY_free);
  if (!key) return InvalidArgument(fmt::format("security: {} is not a PEM private key", key_path));
  if (X509_check_private_key(cert->get(), key.get()) != 1)
    return InvalidArgument(fmt::format("security: {} is not the key of {}", key_path, cert_path));
  auto pca = CheckCert(SecurityFile(o, "permissions_ca.cert.pem"), nullptr, "");
  if (!pca.ok()) return pca.status();
  for (const char* doc : {"governance.p7s", "permissions.p7s"})
    if (!std::filesystem::exists(SecurityFile(o, doc)))
      return InvalidArgument(fmt::format("security: {} is missing", SecurityFile(o, doc)));
  return Status::Ok();
}

std::string DefaultProfilesFile() {
  if (const char* env = std::getenv("LOCUS_DDS_PROFILES"); env != nullptr && *env != '\0')
    return env;
  // An installed binary (PREFIX/bin) finds PREFIX/share/locus/dds/locus_profiles.xml; a binary in
  // the build tree, the source tree's file.
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const auto installed =
        self.parent_path().parent_path() / "share" / "locus" / "dds" / "locus_profiles.xml";
    if (std::filesystem::exists(installed, ec)) return installed.string();
  }
  return LOCUS_DDS_PROFILES_DEFAULT;
}

// The participant QoS that `options` describe (profiles loaded, profile found, server parsed).
StatusOr<fdds::DomainParticipantQos> ParticipantQos(const TransportOptions& options) {
  const std::string file =
      options.profiles_file.empty() ? DefaultProfilesFile() : options.profiles_file;
  LOCUS_RETURN_IF_ERROR(LoadProfiles(file));
  auto* factory = fdds::DomainParticipantFactory::get_instance();
  fdds::DomainParticipantQos qos = factory->get_default_participant_qos();
  if (factory->get_participant_qos_from_profile(options.participant_profile, qos) !=
      ReturnCode_t::RETCODE_OK)
    return InvalidArgument(
        fmt::format("no participant profile '{}' in {}", options.participant_profile, file));
  qos.name(options.name);
  // Every process's first participant has id 0, so the N-th participant on a host (a network
  // namespace) finds its UDP ports by trying the next ones, N times; Fast DDS gives up after
  // 100, and the 101st participant of a host is never met (64 actors and 64 agents on one
  // host: none of them got weights in 90 s; locus-bench scale, docs/DISTRIBUTED.md "Scale").
  // The SHM profile picks its ids itself (below).
  qos.wire_protocol().builtin.mutation_tries = kPortMutationTries;
  LOCUS_RETURN_IF_ERROR(AddTcpTransport(options, qos));
  if (options.shm_segment_bytes > 0) {
    if (options.shm_segment_bytes < (int64_t{1} << 20) ||
        options.shm_segment_bytes > (int64_t{1} << 31))
      return InvalidArgument(fmt::format("a shared-memory segment of {} bytes: not 1 MiB..2 GiB",
                                         options.shm_segment_bytes));
    // A copy: the profile's descriptor is shared with every participant made from it.
    for (auto& t : qos.transport().user_transports)
      if (auto shm =
              std::dynamic_pointer_cast<eprosima::fastdds::rtps::SharedMemTransportDescriptor>(t)) {
        auto sized = std::make_shared<eprosima::fastdds::rtps::SharedMemTransportDescriptor>(*shm);
        const auto bytes = static_cast<uint32_t>(options.shm_segment_bytes);
        sized->segment_size(bytes);
        sized->max_message_size(std::min(shm->max_message_size(), bytes / 4));
        t = sized;
      }
  }
  if (!options.discovery_server.empty()) {
    if (!options.security_dir.empty())
      // Tried (docs/DISTRIBUTED.md, "Security"): a secured server and secured clients never
      // match, whatever GUID prefix the clients are given.
      return InvalidArgument(
          "--discovery-server with --security: Fast DDS 2.9 cannot authenticate participants "
          "through a discovery server (the secure discovery server came with Fast DDS 2.10). "
          "Run a secured multi-host run over TCP: --profile locus_tcp, the learner (or "
          "serve-weights) with --tcp-listen PORT, actors and agents with --tcp-peer IP:PORT");
    eprosima::fastrtps::rtps::RemoteServerAttributes server;
    LOCUS_RETURN_IF_ERROR(ParseServer(options.discovery_server, &server));
    auto& discovery = qos.wire_protocol().builtin.discovery_config;
    discovery.discoveryProtocol = eprosima::fastrtps::rtps::DiscoveryProtocol_t::CLIENT;
    discovery.m_DiscoveryServers.push_back(server);
  }
  if (!options.security_dir.empty()) {
    LOCUS_RETURN_IF_ERROR(CheckSecurity(options));
    auto uri = [&](const std::string& name) {
      return "file://" + std::filesystem::absolute(SecurityFile(options, name)).string();
    };
    auto& props = qos.properties().properties();
    props.emplace_back("dds.sec.auth.plugin", "builtin.PKI-DH");
    props.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_ca", uri("identity_ca.cert.pem"));
    props.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_certificate",
                       uri(options.security_role + ".cert.pem"));
    props.emplace_back("dds.sec.auth.builtin.PKI-DH.private_key",
                       uri(options.security_role + ".key.pem"));
    props.emplace_back("dds.sec.access.plugin", "builtin.Access-Permissions");
    props.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions_ca",
                       uri("permissions_ca.cert.pem"));
    props.emplace_back("dds.sec.access.builtin.Access-Permissions.governance",
                       uri("governance.p7s"));
    props.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions",
                       uri("permissions.p7s"));
    props.emplace_back("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
  }
  return qos;
}

Status CheckTransportOptions(const TransportOptions& options) {
  return ParticipantQos(options).status();
}

Status CheckRunName(std::string_view name, std::string_view what) {
  const bool ok = !name.empty() && name.size() <= 64 &&
                  name.find_first_not_of(
                      "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                      "0123456789._-") == std::string_view::npos;
  if (ok) return Status::Ok();
  return InvalidArgument(
      fmt::format("{} '{}' is not a run name: 1 to 64 of A-Z a-z 0-9 . _ -", what, name));
}

std::string RunNameFrom(std::string_view text) {
  std::string name;
  for (char c : text.substr(0, 64))
    name +=
        std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-' ? c : '_';
  return name.empty() ? "run" : name;
}

void Participant::Listener::on_participant_discovery(
    fdds::DomainParticipant*, eprosima::fastrtps::rtps::ParticipantDiscoveryInfo&& info) {
  using Status = eprosima::fastrtps::rtps::ParticipantDiscoveryInfo;
  std::ostringstream prefix;
  prefix << info.info.m_guid.guidPrefix;
  std::lock_guard<std::mutex> lock(mu_);
  if (info.status == Status::DISCOVERED_PARTICIPANT) {
    participants_.insert(prefix.str());
  } else if (info.status == Status::REMOVED_PARTICIPANT ||
             info.status == Status::DROPPED_PARTICIPANT) {
    participants_.erase(prefix.str());
    participants_with_writers_.erase(prefix.str());
  }
}

void Participant::Listener::on_publisher_discovery(
    fdds::DomainParticipant*, eprosima::fastrtps::rtps::WriterDiscoveryInfo&& info) {
  std::ostringstream prefix;
  prefix << info.info.guid().guidPrefix;
  std::lock_guard<std::mutex> lock(mu_);
  if (info.status != eprosima::fastrtps::rtps::WriterDiscoveryInfo::REMOVED_WRITER)
    participants_with_writers_.insert(prefix.str());
  if (info.info.topicName().to_string() != idl::kWeightsTopic) return;
  std::ostringstream guid;
  guid << info.info.guid();
  if (info.status == eprosima::fastrtps::rtps::WriterDiscoveryInfo::REMOVED_WRITER)
    weights_writers_.erase(guid.str());
  else
    weights_writers_[guid.str()] = info.info.m_qos.m_partition.names();
}

std::set<std::string> Participant::Listener::Runs() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::set<std::string> runs;
  for (const auto& [guid, partitions] : weights_writers_)
    for (const std::string& p : partitions)
      if (!p.empty()) runs.insert(p);
  return runs;
}

bool Participant::Listener::EndpointsSettled() const {
  std::lock_guard<std::mutex> lock(mu_);
  for (const std::string& p : participants_)
    if (!participants_with_writers_.count(p)) return false;
  return true;
}

std::set<std::string> Participant::DiscoveredRuns() const { return listener_.Runs(); }

Status Participant::JoinRun(const std::string& name) {
  LOCUS_RETURN_IF_ERROR(CheckRunName(name, "run"));
  fdds::PublisherQos pub = run_publisher_->get_qos();
  pub.partition().clear();
  pub.partition().push_back(name.c_str());
  fdds::SubscriberQos sub = run_subscriber_->get_qos();
  sub.partition().clear();
  sub.partition().push_back(name.c_str());
  if (run_publisher_->set_qos(pub) != ReturnCode_t::RETCODE_OK ||
      run_subscriber_->set_qos(sub) != ReturnCode_t::RETCODE_OK)
    return Internal(fmt::format("cannot move the run's endpoints to partition '{}'", name));
  options_.run = name;
  return Status::Ok();
}

Status Participant::WatchAllRuns() {
  fdds::SubscriberQos sub = run_subscriber_->get_qos();
  sub.partition().clear();
  sub.partition().push_back("*");
  if (run_subscriber_->set_qos(sub) != ReturnCode_t::RETCODE_OK)
    return Internal("cannot move the run topics' readers to every run's partition ('*')");
  return Status::Ok();
}

StatusOr<bool> Participant::TryJoinTheOnlyRun() {
  if (joined()) return true;
  const std::set<std::string> runs = DiscoveredRuns();
  const auto now = std::chrono::steady_clock::now();
  if (runs.empty()) {
    first_run_seen_ = {};
    return false;
  }
  if (first_run_seen_ == std::chrono::steady_clock::time_point{}) first_run_seen_ = now;
  if (now - first_run_seen_ < std::chrono::seconds(1)) return false;
  if (!listener_.EndpointsSettled() && now - first_run_seen_ < std::chrono::seconds(10))
    return false;
  if (runs.size() > 1)
    return InvalidArgument(
        fmt::format("DDS domain {} holds {} runs ({}): choose one with --run NAME", options_.domain,
                    runs.size(), fmt::join(runs, ", ")));
  LOCUS_RETURN_IF_ERROR(JoinRun(*runs.begin()));
  return true;
}

namespace {
// Shared memory is the participant's only transport (the locus_shm profile).
bool ShmOnly(const fdds::DomainParticipantQos& qos) {
  const auto& transports = qos.transport().user_transports;
  if (qos.transport().use_builtin_transports || transports.empty()) return false;
  for (const auto& t : transports)
    if (!std::dynamic_pointer_cast<eprosima::fastdds::rtps::SharedMemTransportDescriptor>(t))
      return false;
  return true;
}
}  // namespace

StatusOr<std::unique_ptr<Participant>> Participant::Create(const TransportOptions& options) {
  if (options.domain < 0 || options.domain > 232)
    return InvalidArgument(fmt::format("DDS domain {} is not 0..232", options.domain));
  if (!options.run.empty()) LOCUS_RETURN_IF_ERROR(CheckRunName(options.run, "run"));
  std::unique_ptr<Participant> p(new Participant());
  p->options_ = options;
  if (p->options_.profiles_file.empty()) p->options_.profiles_file = DefaultProfilesFile();
  auto qos = ParticipantQos(options);
  if (!qos.ok()) return qos.status();
  if (ShmOnly(*qos) && qos->wire_protocol().participant_id < 0) {
    // idl/shm_housekeeping.h: the segments of dead processes go, and this participant takes
    // ports that no earlier process (a killed predecessor above all) listened on.
    const ShmCleanup cleanup = RemoveDeadShmSegments();
    if (cleanup.segments > 0)
      spdlog::info("removed {} shared-memory segments of dead processes ({:.0f} MiB) from {}",
                   cleanup.segments, cleanup.bytes / 1048576.0, kShmDir);
    const int id = UnusedShmParticipantId(options.domain);
    qos->wire_protocol().participant_id = id;
    if (id >= 0) p->shm_discovery_port_ = ShmUnicastPorts(options.domain, id)[0];
    // Every live SHM participant of the domain is told of this one straight on its own
    // discovery port, besides the domain's shared one: a participant killed while it listened
    // on the shared port can leave it to be regenerated by the next one to open it, and whoever
    // still reads the old copy would never hear of the newcomer (a learner resumed after a
    // SIGKILL then never met its standalone actors: 1 start in 9 under load).
    std::vector<int> peers = LiveShmDiscoveryPorts(options.domain);
    // Simple discovery's traffic grows with the square of the participants: on a 2-core host
    // 96 processes matched in 27 s, 129 never did (docs/DISTRIBUTED.md, "Scale").
    if (peers.size() >= kShmSimpleDiscoveryWarnAt)
      spdlog::warn(
          "{} shared-memory participants already on DDS domain {}: simple discovery's traffic "
          "grows with the square of them (on 2 cores 129 never all matched); beyond about 100 "
          "on a host, run every process with --profile locus_udp --discovery-server IP:PORT",
          peers.size(), options.domain);
    if (options.shm_peer_port > 0) peers.push_back(options.shm_peer_port);
    std::sort(peers.begin(), peers.end());
    peers.erase(std::unique(peers.begin(), peers.end()), peers.end());
    auto& initial = qos->wire_protocol().builtin.initialPeersList;
    for (size_t i = 0; i < peers.size(); ++i) {
      const auto locators = ShmPeerLocators(options.domain, peers[i]);
      if (i == 0) initial.push_back(locators[0]);  // the shared discovery port, once
      initial.push_back(locators[1]);
    }
  }
  auto* factory = fdds::DomainParticipantFactory::get_instance();
  // The listener hears of other participants' writers (DiscoveredRuns); no status callbacks.
  p->participant_ =
      factory->create_participant(options.domain, *qos, &p->listener_, fdds::StatusMask::none());
  if (p->participant_ == nullptr)
    return Internal(fmt::format(
        "cannot create a DDS participant on domain {} with profile '{}'{}", options.domain,
        options.participant_profile,
        options.security_dir.empty()
            ? std::string()
            : fmt::format(" and the security of role {} in {} (the permissions or governance "
                          "document was refused: is it signed by permissions_ca.cert.pem?)",
                          options.security_role, options.security_dir)));
  p->publisher_ = p->participant_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  p->subscriber_ = p->participant_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  p->run_publisher_ = p->participant_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  p->run_subscriber_ = p->participant_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  if (p->publisher_ == nullptr || p->subscriber_ == nullptr || p->run_publisher_ == nullptr ||
      p->run_subscriber_ == nullptr)
    return Internal("cannot create a DDS publisher/subscriber");
  if (!options.run.empty()) LOCUS_RETURN_IF_ERROR(p->JoinRun(options.run));
  return p;
}

Participant::~Participant() {
  if (participant_ == nullptr) return;
  participant_->delete_contained_entities();
  fdds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
}

StatusOr<fdds::Topic*> Participant::TopicOf(const std::string& name, fdds::TypeSupport type) {
  if (auto it = topics_.find(name); it != topics_.end()) return it->second;
  if (type.register_type(participant_) != ReturnCode_t::RETCODE_OK)
    return Internal(fmt::format("cannot register type {}", type.get_type_name()));
  fdds::Topic* topic =
      participant_->create_topic(name, type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
  if (topic == nullptr) return Internal(fmt::format("cannot create topic {}", name));
  topics_[name] = topic;
  return topic;
}

StatusOr<fdds::DataWriter*> Participant::Writer(fdds::Topic* topic, const char* profile) {
  fdds::Publisher* publisher = idl::IsRunTopic(topic->get_name()) ? run_publisher_ : publisher_;
  fdds::DataWriter* w = publisher->create_datawriter_with_profile(topic, profile);
  if (w == nullptr)
    return Internal(fmt::format("cannot create a writer on {} with profile '{}' (is it in {}?)",
                                topic->get_name(), profile, options_.profiles_file));
  return w;
}

StatusOr<fdds::DataReader*> Participant::Reader(fdds::Topic* topic, const char* profile) {
  fdds::Subscriber* subscriber = idl::IsRunTopic(topic->get_name()) ? run_subscriber_ : subscriber_;
  fdds::DataReader* r = subscriber->create_datareader_with_profile(topic, profile);
  if (r == nullptr)
    return Internal(fmt::format("cannot create a reader on {} with profile '{}' (is it in {}?)",
                                topic->get_name(), profile, options_.profiles_file));
  return r;
}

bool WaitUntil(const std::function<bool()>& done, std::chrono::duration<double> timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!done()) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return true;
}

int MatchedReaders(fdds::DataWriter* writer) {
  fdds::PublicationMatchedStatus st;
  writer->get_publication_matched_status(st);
  return st.current_count;
}

int MatchedWriters(fdds::DataReader* reader) {
  fdds::SubscriptionMatchedStatus st;
  reader->get_subscription_matched_status(st);
  return st.current_count;
}

}  // namespace locus::dds
