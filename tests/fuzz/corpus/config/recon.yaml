match:
  search_px: 8
tgv:
  iterations: 50
