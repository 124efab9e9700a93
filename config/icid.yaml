# icid: the embedded default configuration (DESIGN §6). `icid` without --config runs exactly this:
# a simulated camera (the ici-sim renderer, rendering each frame on the fly), results under ./results,
# DDS on loopback only, the control socket ./icid.sock. Every key, its type, range and default: docs/config.md
# (`icid --print-config-reference`). Validate a config with `icid --config FILE --check`.

camera:
  driver: sim                 # sim | replay | aravis (docs/cameras.md)
  sim:
    scene: ei-pyramid         # an ici-sim preset (ici-sim --list)
    frame_rate_hz: 0          # 0: as fast as the pipeline takes frames (no drops)

transport:
  source: camera              # sim and replay know each frame's stage position

recon:
  tgv:
    enabled: true

pipeline:
  matchers: 2                 # matching threads (this machine class has 2 cores)

output:
  dir: results                # one directory per scan: results/<scan id>/ (DESIGN §3 + scan.json)
  keep_tiles: true

record:
  dir: ""                     # set to record every scan as ici-scan/1 (readable by ici-recon)

dds:
  enabled: true               # tiles, scan events, health on DDS (docs/dds.md); ici-sub assembles them
  domain: 0
  config: ""                  # "" = built-in config/cyclonedds-loopback.xml (lo only), unless CYCLONEDDS_URI is set

control:
  socket: icid.sock           # ici-ctl --socket icid.sock status

log:
  level: info
