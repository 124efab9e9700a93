# ici-web's config (docs/web.md): the defaults, written out. Every key is optional; unknown keys, wrong
# types and values out of range are refused with FILE:LINE and the key.
bind: 127.0.0.1        # numeric address; 0.0.0.0 or :: only on purpose (then restrict who reaches it)
port: 8080
dds:
  domain: 0            # the daemon's dds.domain
  config: ""           # Cyclone XML; "" = CYCLONEDDS_URI when set, else the built-in loopback XML
  source: ""           # one daemon's dds.source; "" = every daemon on the domain
  tile_depth: 64
max_clients: 8         # live event streams (browsers) at once; one more is answered 503
client_deadline_s: 10  # longest a connection's read or write may wait
recent_scans: 10       # scans kept (assembled from the bus) with their previews and downloads
data_dir: ""           # "" = $STATE_DIRECTORY (systemd: /var/lib/ici-web), else /tmp/ici-web-<uid>
stale_after_s: 5       # a daemon without Health for this long is shown as gone
live:
  max_tile_px: 128     # a live tile is sent as every step-th cell, step = ceil(tile side / this)
  max_tiles: 4096      # tiles of the running scan kept for browsers that connect mid-scan
