# Issue 17's case: specs/two-photos.yaml printed on a 4-filament FDM printer, the four
# filaments chosen by the compiler from a list of 24 owned PLA filaments
# (specs/filaments/pla-24.csv).  Compare with two-photos-fdm4-nominal.yaml (the 4 filaments
# nominally closest to the pictures' main colours) and with specs/two-photos.yaml (full colour).
name: two-photos-fdm4
surface:
  size_mm: [40, 40]
  bars: [32, 32]
  height_mm: [0.3, 4.0]
  base_mm: 1.0
printer:
  palette: {from: ../../specs/filaments/pla-24.csv, max: 4}
  layer_mm: 0.2
views:
  - {name: landscape, azimuth: 270, elevation: 40, image: ../../specs/images/landscape.jpg}
  - {name: fruit, azimuth: 90, elevation: 40, image: ../../specs/images/fruit.jpg}
optimize:
  seed: 1
  effort: normal
validate: {sweep: false}
outputs: [3mf, stl, pov]
allow_outside: true   # the images and the filament list are the example specs' own
