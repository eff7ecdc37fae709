<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The twin's Fast DDS profile. launch_scripts/twin.sh points every twin process at it
  (FASTRTPS_DEFAULT_PROFILES_FILE; FASTDDS_DEFAULT_PROFILES_FILE for Fast DDS 3) unless the user
  chose a profile file of their own. Only the participant's liveliness, its send sockets'
  buffer and the writers' heartbeat period change; everything else (transports, discovery
  range, QoS) stays as rmw_fastrtps makes it. Why, with the measurements: doc/operations.md, "A cut network".

  A peer drops a participant it has heard nothing from for the lease that participant
  announces. After a cut longer than both leases both sides have dropped each other, and the
  twin's next announcement is a new participant to the peer, which answers at once.

  leaseDuration 12 s: never shorter than a peer's lease (Cyclone DDS 10 s by default) plus one
      announcement period and a second of slack. A peer that drops the twin while the twin
      still holds the peer never gets the twin's endpoints again: Fast DDS 2.14 resends its
      discovery data only to a reader that asks again from sequence number 0, as Fast DDS
      does, and Cyclone asks from 1 (a 5 s lease: no poses 150 s after a 7 s cut). Shorter
      than Fast DDS's 20 s, so a cut of 12 s or more heals within an announcement period.
  leaseAnnouncement 1 s: the longest wait for the twin's announcement once a link is back
      (Fast DDS's default is 3 s). About 150 bytes a second per participant.
  sendSocketBufferSize 212992 bytes: Linux doubles what a socket asks for (socket(7)), capped
      at net.core.wmem_max (212992 by default), so the twin's send sockets hold 416 KiB, twice
      what the kernel queues for a neighbour whose address it is resolving
      (net.ipv4.neigh.*.unres_qlen_bytes, 212992). With the default buffer, equal to that
      queue, a peer gone from the link filled the queue and the socket together, and every
      send blocked until the address resolution failed, about 3 s at a time: a one-process
      twin stalled 2 s during a 10 s cut (2 overruns, RTF 0.52-0.82 over the cut; in six
      processes the others' packets shared the queue, so it dropped before the simulator's
      socket filled). Now the queue drops its oldest packets first and the twin keeps its pace.
  heartbeatPeriod 0.5 s (data writers): a newly matched reader of Cyclone DDS takes no data
      before the writer's first heartbeat, so this bounds its wait for the first sample after
      every (re)discovery (Fast DDS's default is 3 s).
-->
<dds xmlns="http://www.eprosima.com">
    <profiles>
        <participant profile_name="vibsep_twin" is_default_profile="true">
            <rtps>
                <sendSocketBufferSize>212992</sendSocketBufferSize>
                <builtin>
                    <discovery_config>
                        <leaseDuration>
                            <sec>12</sec>
                            <nanosec>0</nanosec>
                        </leaseDuration>
                        <leaseAnnouncement>
                            <sec>1</sec>
                            <nanosec>0</nanosec>
                        </leaseAnnouncement>
                    </discovery_config>
                </builtin>
            </rtps>
        </participant>
        <data_writer profile_name="vibsep_twin_writer" is_default_profile="true">
            <times>
                <heartbeatPeriod>
                    <sec>0</sec>
                    <nanosec>500000000</nanosec>
                </heartbeatPeriod>
            </times>
        </data_writer>
    </profiles>
</dds>
