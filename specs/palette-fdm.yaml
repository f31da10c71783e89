# A 4-filament FDM print: every bar is one of four filaments, 0.2 mm layers, 0.4 mm nozzle.
name: palette-fdm
surface:
  size_mm: [48, 48]          # 24 x 24 bars of 2 mm
  bars: [24, 24]
  height_mm: [0.4, 6.0]
  base_mm: 1.2
printer:
  dpi: 63.5                  # 25.4 / 63.5 = 0.4 mm, the nozzle width
  palette: ["#ffffff", "#000000", "#e02020", "#2060e0"]
  layer_mm: 0.2
base_color: "#ffffff"
views:
  - name: heart
    azimuth: 270
    elevation: 45
    image: images/heart-red.png
  - name: star
    azimuth: 90
    elevation: 45
    image: images/star-blue.png
optimize:
  seed: 0
  effort: normal
outputs: [scad, 3mf, obj, pov]
validate: {sweep: false}
