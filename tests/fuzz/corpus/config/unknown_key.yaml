camera:
  drivr: sim
recon: {match: {search_px: 1e400}}
