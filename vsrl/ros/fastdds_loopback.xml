<?xml version="1.0" encoding="UTF-8" ?>
<!--
  vsrl's loopback-only Fast DDS profile (Fast DDS 2.14, the version ROS 2 Jazzy's wheels bring).

  Loaded through FASTRTPS_DEFAULT_PROFILES_FILE by vsrl/ros/network.py before rclpy initialises.
  Every participant of every vsrl ROS process then:
    - has two transports and no built-in ones (the built-in UDPv4 would open sockets on every
      interface): shared memory (no socket at all; /dev/shm segments, local by construction)
      and one UDPv4 transport limited to the loopback interface (interfaceWhiteList 127.0.0.1);
    - announces itself by unicast to 127.0.0.1 only (initialPeersList), never by multicast:
      a custom metatraffic unicast locator list stops Fast DDS from creating the default
      multicast discovery locator (239.255.0.1), so nothing joins a multicast group;
    - listens for discovery on 127.0.0.1 only; user data goes through shared memory between
      processes of this host, and over UDP on 127.0.0.1 otherwise (the default unicast locators
      are left to Fast DDS so that it adds the shared-memory one; the whitelist keeps the UDP
      one on 127.0.0.1).
  Shared memory first: measured here, a 640 x 480 rgb8 image and a twist back take 3.2 ms
  (median) against 13.5 ms over UDP loopback. A segment of 8 MiB holds several such images.
  Ports are left out so that Fast DDS derives them from the domain and participant ids (the
  RTPS well-known ports), which lets several processes on this host find each other;
  maxInitialPeersRange is how many participant ids on 127.0.0.1 each one sends announcements to.
  See docs/ros.md ("The network rule").
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>vsrl_loopback_udpv4</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>vsrl_shm</transport_id>
        <type>SHM</type>
        <segment_size>8388608</segment_size>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="vsrl_loopback_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>vsrl_shm</transport_id>
          <transport_id>vsrl_loopback_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
