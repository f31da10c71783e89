# A single-extruder layer-swap print (printer.changes: layer), built by tests/test_swaps_build.py
# from a folder holding conftest.write_images' img.png. Not under specs/: make builds those.
name: swap-fdm
surface:
  size_mm: [16, 16]
  bars: [8, 8]
  height_mm: [0.4, 3.0]
  base_mm: 1.0
printer:
  palette: ["#ffffff", "#000000", "#d02020"]
  changes: layer
  min_band_layers: 2
views:
  - name: front
    azimuth: 270
    elevation: 45
    image: img.png
  - name: back
    azimuth: 90
    elevation: 45
    color: "#d02020"
optimize:
  seed: 0
  effort: draft
outputs: [3mf]
