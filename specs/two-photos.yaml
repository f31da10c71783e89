# Two procedural "photos" (specs/make_images.py draws them; they are not photographs):
# a landscape from the front and a still life from behind.  Both are centre-cropped to the
# square footprint (4:3 landscape and 3:4 portrait JPEGs).
name: two-photos
surface:
  size_mm: [40, 40]
  bars: [32, 32]
  height_mm: [0.3, 4.0]
  base_mm: 1.0
views:
  - name: landscape
    azimuth: 270
    elevation: 40
    image: images/landscape.jpg
  - name: fruit
    azimuth: 90
    elevation: 40
    image: images/fruit.jpg
optimize:
  seed: 1
  effort: normal
validate: {sweep: false}
outputs: [scad, 3mf, stl, obj, pov]   # STEP of many side segments is slow; see paper-bw
