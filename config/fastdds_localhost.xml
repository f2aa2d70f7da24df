<?xml version="1.0" encoding="UTF-8" ?>
<!--
  gear_ros default Fast DDS profile (applied by gear_ros.rosenv): every DDS socket on the
  loopback interface only, plus shared memory. Discovery alone kept on this host
  (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) still leaves the unicast sockets bound to every
  interface, where a peer on another host that names this host as a static peer is answered.
  Opt out for a multi-host setup: GEAR_ROS_NETWORK=hosts (or set your own
  FASTDDS_DEFAULT_PROFILES_FILE / FASTRTPS_DEFAULT_PROFILES_FILE).
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>gear_ros_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>gear_ros_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="gear_ros_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>gear_ros_udp_loopback</transport_id>
          <transport_id>gear_ros_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
