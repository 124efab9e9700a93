# icid on a production line: a GigE Vision camera, the stage's encoder over Modbus TCP, four LED lights
# selected over GPIO, the PLC on the line network. A template: change the addresses, the optics and the
# lines to your rig, then `icid --config line.yaml --check`. Every key: docs/config.md.
#   Camera    docs/cameras.md      Encoder  docs/encoder.md     Strobe  docs/strobe.md
#   PLC       docs/modbus.md       Lifecycle and faults  docs/daemon.md

camera:
  driver: aravis
  aravis:
    address: 192.168.10.2     # the camera, opened by address (no discovery broadcast)
    pixel_format: Mono8
    frame_rate_hz: 200        # free-running: the strobe thread follows this clock
    exposure_us: 300
    buffer_count: 32
    packet_socket: false
    socket_buffer_bytes: 33554432

geometry:                     # DESIGN §1: the optics and the lights the camera looks through
  pixel_pitch_mm: 0.022
  projection_center_mm: 300.0
  light_names: "N,E,S,W"
  light_directions: [0.0, -0.6, 0.8,  0.6, 0.0, 0.8,  0.0, 0.6, 0.8,  -0.6, 0.0, 0.8]
  sequence: [0, 1, 2, 3]      # light fired for frame counter n: sequence[n mod 4]
  sequence_origin: counter

transport:
  source: encoder             # every frame placed by the stage encoder at its exposure time
  speed_mm_s: 10.0            # nominal: the frame step of the search range, and the fallback speed
  exposure_delay_us: 1500     # exposure middle -> frame on the host (exposure/2 + readout + transfer)
  encoder:
    host: 192.168.10.3        # the stage controller (Modbus TCP server)
    port: 502
    unit: 1
    table: holding
    address: 100              # int32 counts, high word first, in holding 100-101
    counts_per_mm: 1000
    poll_hz: 1000
    sign: 1
    stale_ms: 50
    fallback: fault           # a stale encoder fails the scan (fault 10) instead of guessing

strobe:
  mode: select                # one light-select line per light; the camera's exposure output fires them
  backend: gpiod
  chip: gpiochip0
  lines: [17, 18, 27, 22]     # GPIO line offset per light, in light order
  active_low: false
  settle_us: 20

modbus:
  bind: 192.168.10.1          # this host's address on the line network
  port: 502
  allow: [192.168.10.0/24]    # the PLC and the HMI

output:
  dir: results                # relative to the working directory (/var/lib/icid under systemd)

log:
  level: info
