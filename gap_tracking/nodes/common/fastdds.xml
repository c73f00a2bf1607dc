<?xml version="1.0" encoding="UTF-8" ?>
<!-- gap_tracking's Fast DDS defaults, used by its node processes when no Fast DDS
     profile of your own is set (FASTRTPS_DEFAULT_PROFILES_FILE,
     FASTDDS_DEFAULT_PROFILES_FILE or DEFAULT_FASTRTPS_PROFILES.xml in the working
     directory). ROS QoS (reliability, history, depth, durability) still comes from
     the nodes; this file sets only what ROS has no QoS for. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="gap_tracking_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <!-- A participant that starts announces itself at once, but learns of those
               already running only when they announce themselves again: every 3 s by
               default, so a node started beside a running graph waited up to 3 s for its
               matches; every 250 ms it waits at most that (a few hundred bytes each). -->
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>250000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="gap_tracking_writer" is_default_profile="true">
    <times>
      <!-- A reliable reader acknowledges on a heartbeat. Fast DDS sends one every
           3 s by default, so a node that waits at its stop until its last messages
           are acknowledged waited up to 3 s; every 200 ms it waits at most that (50 ms
           made the 1 kHz replay's latency p99 a little worse on 2 cores). -->
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>200000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
