<?xml version="1.0" encoding="UTF-8" ?>
<!--
  locus DDS profiles: the transports of one host and of several, and the QoS of every topic,
  defined once (docs/DISTRIBUTED.md). Every locus process loads this file (or the one named by
  LOCUS_DDS_PROFILES / dds-profiles) and picks a participant profile by name.
  Measured reasons for the values: docs/FASTDDS_NOTES.md.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <!-- One host: shared memory only. The 512 KiB default segment is far below a trajectory
           chunk (MBs) and a weights sample; with UDP in the list every sample would be cut into
           64 KB fragments even over SHM. -->
      <transport_descriptor>
        <transport_id>locus_shm_transport</transport_id>
        <type>SHM</type>
        <segment_size>67108864</segment_size>
        <maxMessageSize>4194304</maxMessageSize>
        <!-- How long a process opening a port waits for the port's listeners to show they are
             alive; a listener that does not is taken for dead and the port is made anew. 100 ms
             took live but busy listeners on a loaded 2-core host for dead: the shared
             discovery port was remade while the learner still listened on the old one, and
             restarted actors never met it (locus-bench soak; docs/DISTRIBUTED.md, "Soak").
             1000 ms is Fast DDS's default. -->
        <healthy_check_timeout_ms>1000</healthy_check_timeout_ms>
      </transport_descriptor>
      <!-- Several hosts: UDPv4 with 4 MiB socket buffers (net.core.rmem_max / wmem_max cap them). -->
      <transport_descriptor>
        <transport_id>locus_udp_transport</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
      <!-- The loopback only: a discovery server's traffic on one host (locus_shm_ds). -->
      <transport_descriptor>
        <transport_id>locus_loopback_transport</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="locus_shm">
      <rtps>
        <userTransports>
          <transport_id>locus_shm_transport</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>

    <!-- One host, many processes: the data on shared memory, discovery through a server on
         the loopback (pass 127.0.0.1:PORT as discovery-server). Simple discovery's traffic
         grows with the square of the participants: on 2 cores 129 processes never all matched
         with locus_shm (docs/DISTRIBUTED.md, "Scale"). -->
    <participant profile_name="locus_shm_ds">
      <rtps>
        <userTransports>
          <transport_id>locus_shm_transport</transport_id>
          <transport_id>locus_loopback_transport</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>

    <!-- With a discovery server, pass its IP:PORT to the process (discovery-server); the
         participant then becomes its client. -->
    <participant profile_name="locus_udp">
      <rtps>
        <userTransports>
          <transport_id>locus_udp_transport</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>

    <!-- Several hosts over TCP (SPEC section 4): the learner listens (tcp-listen PORT) and the
         others connect to it (tcp-peer IP:PORT); the TCPv4 transport is made in code from those
         two options (idl/dds.cc), since the listening port differs by process. Discovery runs
         over the same connections (initial peers, no multicast). -->
    <participant profile_name="locus_tcp">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>

    <!-- locus/weights: the newest policy for every late joiner, at once. -->
    <data_writer profile_name="locus_weights_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>5</sec></max_blocking_time></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
      </qos>
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
    <data_reader profile_name="locus_weights_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
      </qos>
    </data_reader>

    <!-- locus/trajectories: keyed by actor, reliable. The reader keeps every chunk (KEEP_ALL, no
         instance limit: the default of 10 instances silently drops the 11th actor), so it
         acknowledges a chunk as soon as it arrives, whether or not the learner has taken it.
         Its memory is bounded by the learner instead (learner_transport.cc): the reader's
         listener takes each chunk as it arrives into a queue of bounded bytes. Resource limits
         here cannot do it on Fast DDS 2.9.1: a sample the reader refuses for them stays
         unacknowledged, but once there is room its repair is not reliable (a second later:
         never, in 10 of 10 runs), and every later sample of its writer waits behind it
         (IdlTest.AReaderAtItsResourceLimitsLeavesTheRefusedSampleUnacknowledged).
         The writer keeps its last 8 chunks for repairs (bounded memory on the actor; measured:
         a KEEP_ALL writer in 2.9.1 keeps acknowledged chunks, fills max_samples and then fails
         every write). The actor waits for the previous chunk's acknowledgement before writing
         the next (actor_transport.cc), so nothing unacknowledged is overwritten; a gap in
         chunk_seq would still be counted by the learner. -->
    <data_writer profile_name="locus_trajectory_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>10</sec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
    <data_reader profile_name="locus_trajectory_reader">
      <topic>
        <historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos>
          <max_samples>0</max_samples>
          <max_instances>0</max_instances>
          <max_samples_per_instance>0</max_samples_per_instance>
          <allocated_samples>4</allocated_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
    </data_reader>

    <!-- locus/actor_status: one heartbeat instance per actor; its writer's liveliness lease
         lets readers notice a dead actor. -->
    <data_writer profile_name="locus_heartbeat_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
      </topic>
      <qos>
        <reliability><kind>BEST_EFFORT</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <liveliness>
          <kind>AUTOMATIC</kind>
          <lease_duration><sec>2</sec></lease_duration>
          <announcement_period><sec>0</sec><nanosec>500000000</nanosec></announcement_period>
        </liveliness>
      </qos>
    </data_writer>
    <data_reader profile_name="locus_heartbeat_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>0</max_samples>
          <max_instances>0</max_instances>
          <max_samples_per_instance>0</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability><kind>BEST_EFFORT</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <liveliness>
          <kind>AUTOMATIC</kind>
          <lease_duration><sec>2</sec></lease_duration>
        </liveliness>
      </qos>
    </data_reader>

    <!-- locus/learner_status: the newest status, also for a monitor that joins late. -->
    <data_writer profile_name="locus_status_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
      </qos>
    </data_writer>
    <data_reader profile_name="locus_status_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
      </qos>
    </data_reader>

    <!-- locus-monitor's locus/learner_status reader: every run's newest status at once (one
         writer per run, each TRANSIENT_LOCAL), so deeper than one sample. -->
    <data_reader profile_name="locus_monitor_status_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>64</depth></historyQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
      </qos>
    </data_reader>

    <!-- locus/agent/observation and locus/agent/action: one decision at a time per agent,
         reliable, keyed by (team, agent); no instance limit (teams of any size). -->
    <data_writer profile_name="locus_agent_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>4</depth></historyQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
    <data_reader profile_name="locus_agent_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>4</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>0</max_samples>
          <max_instances>0</max_instances>
          <max_samples_per_instance>0</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
    </data_reader>
  </profiles>
</dds>
