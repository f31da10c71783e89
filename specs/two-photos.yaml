# Two procedural "photos" (specs/make_images.py draws them; they are not photographs):
# a landscape from the front and a still life from behind.  Both are centre-cropped to the
# square footprint (4:3 landscape and 3:4 portrait JPEGs).  The two views look from opposite
# sides, so every bar carries a ridge whose two faces are turned toward them (surface.shape:
# ridges, issue 22): each view sees the faces painted for it.
name: two-photos
surface:
  size_mm: [40, 40]
  bars: [32, 32]
  height_mm: [0.3, 4.0]
  base_mm: 1.0
  shape: ridges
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
