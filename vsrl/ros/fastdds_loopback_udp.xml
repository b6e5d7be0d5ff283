<?xml version="1.0" encoding="UTF-8" ?>
<!--
  vsrl's UDP-only loopback Fast DDS profile (Fast DDS 2.14): fastdds_loopback.xml without the
  shared-memory transport, for comparison (vsrl bench ros, docs/bench/ros.md) and for hosts
  where /dev/shm is unusable. Selected by VSRL_ROS_TRANSPORT=udp (vsrl/ros/network.py).
  Every participant of every vsrl ROS process then:
    - has one UDPv4 transport, limited to the loopback interface (interfaceWhiteList 127.0.0.1),
      and no built-in transports (the built-in UDPv4 would open sockets on every interface);
    - announces itself by unicast to 127.0.0.1 only (initialPeersList), never by multicast:
      a custom metatraffic unicast locator list stops Fast DDS from creating the default
      multicast discovery locator (239.255.0.1), so nothing joins a multicast group;
    - listens for discovery and user data on 127.0.0.1 only.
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
    </transport_descriptors>

    <participant profile_name="vsrl_loopback_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>vsrl_loopback_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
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
