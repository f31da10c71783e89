# Issue 17's baseline: two-photos-fdm4.yaml with the 4 filaments of specs/filaments/pla-24.csv
# nominally closest to the pictures' 4 main colours (k-means of the target pixels, then the
# nearest filament to each centre), instead of the 4 the compiler chooses.
name: two-photos-fdm4-nominal
surface:
  size_mm: [40, 40]
  bars: [32, 32]
  height_mm: [0.3, 4.0]
  base_mm: 1.0
printer:
  # bandfit.nominal_palette of pla-24.csv: Gray, Dark Gray, Yellow, Brown
  palette: ["#8e9089", "#545454", "#f4ee2a", "#9d432c"]
  layer_mm: 0.2
views:
  - {name: landscape, azimuth: 270, elevation: 40, image: ../../specs/images/landscape.jpg}
  - {name: fruit, azimuth: 90, elevation: 40, image: ../../specs/images/fruit.jpg}
optimize:
  seed: 1
  effort: normal
validate: {sweep: false}
outputs: [3mf, stl, pov]
allow_outside: true   # the images (and the filament list) are the example specs' own
