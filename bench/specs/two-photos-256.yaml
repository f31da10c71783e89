# Issue 24's large plate (bench/bench_build.py): specs/two-photos.yaml's two views at
# 256 x 256 bars on a 160 mm plate, optimised in 64 x 64 tiles with the viewing model on
# (the spec's default viewing: cone, near eye, overcast sky), default effort, every default
# output.  Its figures are compared with two-photos-256-ref128.yaml (the same plate untiled
# at 128 x 128 bars).
name: two-photos-256
surface:
  size_mm: [160, 160]
  bars: [256, 256]
  height_mm: [0.3, 4.0]
  base_mm: 1.0
views:
  - {name: landscape, azimuth: 270, elevation: 40, image: ../../specs/images/landscape.jpg}
  - {name: fruit, azimuth: 90, elevation: 40, image: ../../specs/images/fruit.jpg}
optimize:
  seed: 1
  tile: [64, 64]
allow_outside: true   # the images are the example specs' own (specs/images)
