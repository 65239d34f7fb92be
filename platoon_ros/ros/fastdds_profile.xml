<?xml version="1.0" encoding="UTF-8" ?>
<!--
  platoon_ros on loopback (domain.ros_environment sets FASTDDS_DEFAULT_PROFILES_FILE to this file
  when discovery stays on this machine and the user has not set one).

  Every per-step topic is reliable. By default a reliable writer adds a heartbeat to every sample,
  and every reader answers each one with an acknowledgement: in lockstep that doubles the messages
  and wakes Fast DDS's event thread in every process at every step. Here writers announce
  heartbeats on a 100 ms period instead. A reader still finds a gap at once from the next
  sample's sequence number; a lost last sample (which the shared-memory transport does not lose)
  would be repaired within 100 ms. Only writer timing changes: nothing that QoS matching compares,
  so tools started with other settings still match (bench/FINDINGS.md).
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="platoon_ros_writer" is_default_profile="true">
      <qos>
        <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
      </qos>
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
