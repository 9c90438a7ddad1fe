<?xml version="1.0" encoding="UTF-8" ?>
<!--
  hydro_ftc local DDS scope (Fast DDS 2.14, rmw_fastrtps_cpp): every socket on 127.0.0.1, no
  multicast. The data go over UDP loopback: the default unicast locators below are UDP only,
  so the SHM transport opens no port (measured; docs/architecture.md "Tests", "Lockstep speed"). Loaded through
  FASTRTPS_DEFAULT_PROFILES_FILE by hydro_ftc.graph_env together with
  ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (so that rmw_fastrtps adds no transport of its
  own). Reliable writers send a heartbeat every 100 ms (below); no datagram above 65000 bytes
  is received (a stock sender's fragments of an oversize sample are dropped), into 4 MiB
  socket buffers. See docs/security.md.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>hydro_ftc_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>hydro_ftc_udp_loopback</transport_id>
      <type>UDPv4</type>
      <!-- participants 0..31 of the domain on this machine are announced to -->
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <!-- the longest datagram sent and received (stock 65500). Fast DDS reads a datagram into
           a buffer of this size and drops a longer one: a stock sender (ros2 bag play, any node
           without this profile) cuts a sample of more than ~64 kB into ~65.4 kB fragments,
           which are dropped here before any reassembly, so an oversize stray never reaches a
           node (measured: 65300 drops them, 65450 does not; docs/security.md) -->
      <maxMessageSize>65000</maxMessageSize>
      <!-- 4 MiB socket receive buffers (Linux default 212992 B; capped by net.core.rmem_max):
           the stock sender re-sends the dropped fragments on every NACK, and with the default
           buffer that burst crowds the graph's own datagrams out of the socket (measured:
           benchmarks/bench_oversize_graph.py with its stock intruder; docs/security.md) -->
      <receiveBufferSize>4194304</receiveBufferSize>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="hydro_ftc_loopback" is_default_profile="true">
    <rtps>
      <builtin>
        <!-- unicast only: no multicast listener, discovery by unicast to 127.0.0.1 -->
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <defaultUnicastLocatorList>
        <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
      </defaultUnicastLocatorList>
      <userTransports>
        <transport_id>hydro_ftc_shm</transport_id>
        <transport_id>hydro_ftc_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <!--
    Every DataWriter (rmw_fastrtps applies this default profile to each ROS publisher and sets
    only the ROS QoS on top): a reliable writer sends a HEARTBEAT every 100 ms while a reader
    has not acknowledged everything (Fast DDS default: 3 s). A sample lost on the loopback
    socket (a full receive buffer) holds back every later sample of that writer until the
    reader's ACKNACK, which answers a HEARTBEAT: repaired within ~0.1 s instead of up to 3 s,
    well inside the 2 s a node waits for its acknowledgements at the end of a run (measured:
    benchmarks/bench_reliable_repair.py; docs/architecture.md "Tests"). nackResponseDelay
    (writer) and heartbeatResponseDelay (reader) keep their 5 ms defaults.
  -->
  <data_writer profile_name="hydro_ftc_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
