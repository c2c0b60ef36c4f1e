<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for every process of the graph (ear_force_ros.wiring.use_discovery_profile points
  FASTRTPS_DEFAULT_PROFILES_FILE here unless you set a profile file yourself).

  Two changes from Fast DDS 2.14's defaults. First, a new participant announces itself 30 times, 100 ms apart (the
  default is 5), before it falls back to the 3 s announcement period. The graph starts five or six processes at once, and
  with the default a node was often found by the others only at the next 3 s announcement: on the 2-core machine
  (2026-12-24) "every topic flows" came 3.8-4.1 s after the launch with the default and 1.1-1.7 s with this profile
  (docs/benchmarks.md). Fast DDS's "initial announcements" exist for participants started together.

  Second, every writer's heartbeat every 0.1 s (below). Nothing else: transports, interfaces and the discovery range
  stay rmw_fastrtps_cpp's (ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_STATIC_PEERS apply as without the file).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="ear_force_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>30</count>
            <period>
              <sec>0</sec>
              <nanosec>100000000</nanosec>
            </period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <!-- Every writer: a heartbeat every 0.1 s, not Fast DDS's 3 s. A reliable reader that missed samples (a process that
       got no CPU for a while) asks for them again only on a heartbeat, and a node that stops waits for its readers'
       acknowledgements (ear_force_ros.wiring.flush): measured 2026-12-25, Publisher.wait_for_all_acked took 1.4 s on
       average with the default and 52 ms with 0.1 s (20 waits, 250 samples apart). -->
  <data_writer profile_name="ear_force_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
