<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS on loopback only (docs/dds.md): what the embedded icid.yaml, scripts/demo.sh and the
     tests use. Bound to lo, no multicast, discovery by unicast to 127.0.0.1: every participant takes a
     participant index (a port pair) and peers probe indices 0..MaxAutoParticipantIndex, so several
     processes on this host find each other without multicast. Nothing leaves the host. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
      <!-- Loopback carries 64 KiB datagrams: fewer, larger fragments for 256x256 tiles. -->
      <MaxMessageSize>65000B</MaxMessageSize>
      <FragmentSize>61000B</FragmentSize>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
    </Discovery>
    <Internal>
      <!-- A whole tile (3.4 MB with 4 lights and normals) arrives as one burst of fragments: a receive
           buffer that holds it avoids losses and their 100 ms repair round (p50 100 ms -> 2.5 ms,
           docs/dds.md). Capped by net.core.rmem_max; a smaller grant costs latency, not data. -->
      <SocketReceiveBufferSize min="default" max="4MB"/>
      <Watermarks>
        <WhcHigh>8MB</WhcHigh>
      </Watermarks>
    </Internal>
  </Domain>
</CycloneDDS>
