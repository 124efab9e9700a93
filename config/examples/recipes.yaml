# icid with two recipes on the simulated camera: the PLC selects one per scan (Modbus holding 3 = the
# index in `recipes`, docs/modbus.md "Recipes and the verdict") and reads the verdict from input 14.
#   build/bin/icid --config config/examples/recipes.yaml --check
#   build/bin/icid --config config/examples/recipes.yaml --once --part 1 --recipe 0    # verdict pass
#   build/bin/icid --config config/examples/recipes.yaml --once --part 2 --recipe 1    # verdict fail
# The sim's pyramid is 0.4 mm high on a flat plate; its apex is a small part of the grid, so the robust
# maximum (99.5th percentile of the valid heights) is ~0.27 mm. Recipe 0 accepts it (coverage 85%, mean
# confidence 0.69); recipe 1 wants parts no higher than 0.2 mm and rejects it ("height_max_mm: robust
# maximum 0.2652 mm > 0.2000 mm"). Everything but `recipes` is config/icid.yaml.

camera:
  driver: sim
  sim:
    scene: ei-pyramid
    frame_rate_hz: 0

transport:
  source: camera

recon:
  tgv:
    enabled: true

pipeline:
  matchers: 2

output:
  dir: results
  keep_tiles: true

control:
  socket: icid.sock

recipes:
  - name: pyramid                 # recipe 0
    height_range_mm: [-0.5, 1.0]  # the matcher searches only this (instead of recon.match.height_range_mm)
    # region_mm: [x0, y0, x1, y1] # result grid mm; default the whole grid
    height_min_mm: -0.3           # robust minimum (0.5th percentile) of the valid heights
    height_max_mm: 0.6            # robust maximum (99.5th percentile)
    robust_fraction: 0.005
    coverage_min: 0.2             # cells with confidence >= 0.1
    mean_confidence_min: 0.1
  - name: flat-0.2                # recipe 1
    height_range_mm: [-0.5, 1.0]
    height_max_mm: 0.2
