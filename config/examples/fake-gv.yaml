# icid against Aravis' fake GigE Vision camera, as shipped:
#   arv-fake-gv-camera-0.8 -i 127.0.0.1 &
#   build/bin/icid --config config/examples/fake-gv.yaml
#   build/bin/ici-ctl --socket icid.sock start --part 1
# The fake camera serves a synthetic test pattern (here a 512x512 Mono8 region of interest), so heights are meaningless; what
# this exercises is the GigE Vision path: connection, streaming, counters, loss and reconnection.
# For a real camera change camera.aravis.address, the geometry and the transport (docs/cameras.md).

camera:
  driver: aravis
  aravis:
    address: 127.0.0.1        # open by address: no discovery broadcast
    pixel_format: Mono8
    roi: {x: 0, y: 0, width: 512, height: 512}
    frame_rate_hz: 25
    buffer_count: 16
    packet_socket: false      # plain UDP sockets (the packet socket needs CAP_NET_RAW)
    socket_buffer_bytes: 16777216

geometry:                     # the optics and lights the camera looks through (DESIGN §1)
  pixel_pitch_mm: 0.022
  projection_center_mm: 300.0
  principal_point_px: []      # the sensor centre
  light_names: "C1,C2,C3,C4"
  light_directions: [0.0, -0.6, 0.8,  0.6, 0.0, 0.8,  0.0, 0.6, 0.8,  -0.6, 0.0, 0.8]
  sequence: [0, 1, 2, 3]      # light fired for frame counter n: sequence[n mod 4]

transport:
  source: nominal
  # 0.022 mm (1 px) per frame at 25 frames/s toward -v: the way the fake's pattern, (x + y + frame id)
  # mod 255, moves, so that matching finds heights (about 40 % of the grid); a transport the pattern does
  # not follow can leave a scan with no height at all, which fails it (fault reconstruction).
  speed_mm_s: -0.55

recon:
  match:
    transport_check: warn     # the fake's pattern does not ride the stage: log the disagreement, go on

scan:
  max_frames: 200             # a scan ends after 200 frames (or at stop)
  frame_timeout_s: 2

output:
  dir: results

control:
  socket: icid.sock
