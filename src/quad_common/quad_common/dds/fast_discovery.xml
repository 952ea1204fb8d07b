<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile applied by quad_common.ros_support.apply_ros_env_defaults (through
  FASTRTPS_DEFAULT_PROFILES_FILE) unless the user names a profile file of their own.

  Fast DDS's defaults announce a new participant 5 times 100 ms apart, then every 3 s: a node that starts
  after another's first half second is found up to 3 s late, and a flight's start gate waited for it in 3
  of 5 runs on the project's 2-core machine. Here a participant announces itself 40 times 50 ms apart
  (its first 2 s), then every 0.2 s. Discovery only: transports, and so the loopback-only range that
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST sets, are untouched.

  Every data writer (the default data_writer profile) heartbeats every 50 ms while it has samples not yet
  acknowledged, not Fast DDS's 3 s: a reader acknowledges only after a heartbeat, so at each node's stop
  the last messages stayed unacknowledged for the whole 1 s the node waits for them (every flight waited
  that second). Heartbeats are not sent once everything is acknowledged. ROS's QoS is applied on top.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="nnmpc_fast_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>40</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>200000000</nanosec></leaseAnnouncement>
          <leaseDuration><sec>10</sec><nanosec>0</nanosec></leaseDuration>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="nnmpc_quick_heartbeat" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
