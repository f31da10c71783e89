# The reference of two-photos-256.yaml (issue 24): the same 160 mm plate and views, untiled
# at 128 x 128 bars (bars twice as wide: the scaled-up design), each view on its own 128 x 128
# pixel grid.  (At the 256-bar plate's 256 x 256 pixels the untiled optimiser would hold 3.7 M
# ray cells, about 3.7 GB, over limits.ray_cells: so the reference is measured against the same
# pictures at 128 x 128 pixels, which favours it: its targets lack the finer detail.)
name: two-photos-256-ref128
surface:
  size_mm: [160, 160]
  bars: [128, 128]
  height_mm: [0.3, 4.0]
  base_mm: 1.0
views:
  - {name: landscape, azimuth: 270, elevation: 40, image: ../../specs/images/landscape.jpg}
  - {name: fruit, azimuth: 90, elevation: 40, image: ../../specs/images/fruit.jpg}
optimize:
  seed: 1
allow_outside: true   # the images are the example specs' own (specs/images)
