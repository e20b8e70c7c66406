<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS settings for every ballplate process (see docs/interfaces.md, "DDS
  settings"). Loaded by ballplate_common.node_common.use_project_dds_profile()
  unless FASTRTPS_DEFAULT_PROFILES_FILE already names a profile of your own.
  Nothing here changes a ROS QoS; only discovery and retransmission timing.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="ballplate_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <!-- Announce a new participant 10 times at 100 ms (default 5), then every
               0.5 s (default 3 s): a node that missed the first burst (a loaded
               machine, a restarted plant) is found within about 0.5 s, not 3 s. -->
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          <!-- A killed node leaves the graph after 10 s (default 20 s). -->
          <leaseDuration><sec>10</sec><nanosec>0</nanosec></leaseDuration>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="ballplate_writer" is_default_profile="true">
    <times>
      <!-- A reliable writer re-announces what it holds every 100 ms (default 3 s),
           so a sample a newly matched reader missed is repaired within 0.1 s. -->
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      <!-- After a sample goes to a reliable reader in another process, NACKs for it
           are ignored for this long (default 0). Every such send starts this timer
           unless it is already pending; with 0 it never is, so every send woke the
           writer's event thread from the publishing thread, for every message of
           every step when a recorder runs beside the lockstep loop
           (docs/benchmarks.md, "What recording costs the demo"). With 10 ms most
           sends find it pending. A sample the reader lost is resent on its next
           NACK after the 10 ms (the 100 ms heartbeat asks for one). The
           integration tests' graph fixture fails any node whose output shows that
           Fast DDS refused this file. -->
      <nackSupressionDuration><sec>0</sec><nanosec>10000000</nanosec></nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
