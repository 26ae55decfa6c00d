#include "idl/dds.h"

#include <cstdlib>
#include <mutex>
#include <set>
#include <thread>

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/rtps/attributes/ServerAttributes.h>
#include <fastrtps/utils/IPLocator.h>
#include <fmt/format.h>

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

Status ParseServer(const std::string& address,
                   eprosima::fastrtps::rtps::RemoteServerAttributes* server) {
  const auto colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0)
    return InvalidArgument(fmt::format("discovery server '{}' is not IP:PORT", address));
  const std::string ip = address.substr(0, colon);
  int port = 0;
  try {
    size_t used = 0;
    port = std::stoi(address.substr(colon + 1), &used);
    if (used != address.size() - colon - 1) port = -1;
  } catch (const std::exception&) {
    port = -1;
  }
  if (port <= 0 || port > 65535)
    return InvalidArgument(fmt::format("discovery server '{}': port is not 1..65535", address));
  eprosima::fastrtps::rtps::Locator_t locator;
  if (!eprosima::fastrtps::rtps::IPLocator::setIPv4(locator, ip) ||
      !eprosima::fastrtps::rtps::IPLocator::isIPv4(ip))
    return InvalidArgument(
        fmt::format("discovery server '{}': '{}' is not an IPv4 address", address, ip));
  locator.port = static_cast<uint32_t>(port);
  server->ReadguidPrefix(kServerPrefix);
  server->metatrafficUnicastLocatorList.push_back(locator);
  return Status::Ok();
}

}  // namespace

std::string DefaultProfilesFile() {
  if (const char* env = std::getenv("LOCUS_DDS_PROFILES"); env != nullptr && *env != '\0')
    return env;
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
  if (!options.discovery_server.empty()) {
    eprosima::fastrtps::rtps::RemoteServerAttributes server;
    LOCUS_RETURN_IF_ERROR(ParseServer(options.discovery_server, &server));
    auto& discovery = qos.wire_protocol().builtin.discovery_config;
    discovery.discoveryProtocol = eprosima::fastrtps::rtps::DiscoveryProtocol_t::CLIENT;
    discovery.m_DiscoveryServers.push_back(server);
  }
  return qos;
}

Status CheckTransportOptions(const TransportOptions& options) {
  return ParticipantQos(options).status();
}

StatusOr<std::unique_ptr<Participant>> Participant::Create(const TransportOptions& options) {
  if (options.domain < 0 || options.domain > 232)
    return InvalidArgument(fmt::format("DDS domain {} is not 0..232", options.domain));
  std::unique_ptr<Participant> p(new Participant());
  p->options_ = options;
  if (p->options_.profiles_file.empty()) p->options_.profiles_file = DefaultProfilesFile();
  auto qos = ParticipantQos(options);
  if (!qos.ok()) return qos.status();
  auto* factory = fdds::DomainParticipantFactory::get_instance();
  p->participant_ = factory->create_participant(options.domain, *qos);
  if (p->participant_ == nullptr)
    return Internal(fmt::format("cannot create a DDS participant on domain {} with profile '{}'",
                                options.domain, options.participant_profile));
  p->publisher_ = p->participant_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  p->subscriber_ = p->participant_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  if (p->publisher_ == nullptr || p->subscriber_ == nullptr)
    return Internal("cannot create a DDS publisher/subscriber");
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
  fdds::DataWriter* w = publisher_->create_datawriter_with_profile(topic, profile);
  if (w == nullptr)
    return Internal(fmt::format("cannot create a writer on {} with profile '{}' (is it in {}?)",
                                topic->get_name(), profile, options_.profiles_file));
  return w;
}

StatusOr<fdds::DataReader*> Participant::Reader(fdds::Topic* topic, const char* profile) {
  fdds::DataReader* r = subscriber_->create_datareader_with_profile(topic, profile);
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
