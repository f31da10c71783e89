# Four solid colours from four sides, optimised as one repeating 8 x 8 unit tiled 4 x 4.
name: cmyk-4view
surface:
  size_mm: [32, 32]
  bars: [32, 32]
  height_mm: [0.2, 4.0]
  base_mm: 1.0
views:
  - {name: cyan, azimuth: 0, elevation: 30, color: "#00aeef"}
  - {name: magenta, azimuth: 90, elevation: 30, color: "#ec008c"}
  - {name: yellow, azimuth: 180, elevation: 30, color: "#fff200"}
  - {name: black, azimuth: 270, elevation: 30, color: "#000000"}
repeat:
  unit: [8, 8]
optimize:
  seed: 0
  effort: normal
  segments: true           # each side face its own colour: each view sees its own faces
validate: {sweep: false}
outputs: [scad, 3mf, stl, obj, pov]   # STEP of many side segments is slow; see paper-bw
