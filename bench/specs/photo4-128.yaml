# Benchmark spec (bench/bench_build.py, issue 16): 128 x 128 bars, four views of two photos
# (specs/make_images.py draws them) at azimuths 0/90/180/270, elevation 40, the default
# effort and every default output (STEP and POV-Ray validation included).
name: photo4-128
surface:
  size_mm: [128, 128]
  bars: [128, 128]
  height_mm: [0.3, 4.0]
  base_mm: 1.0
views:
  - {name: landscape-0, azimuth: 0, elevation: 40, image: ../../specs/images/landscape.jpg}
  - {name: fruit-90, azimuth: 90, elevation: 40, image: ../../specs/images/fruit.jpg}
  - {name: landscape-180, azimuth: 180, elevation: 40, image: ../../specs/images/landscape.jpg}
  - {name: fruit-270, azimuth: 270, elevation: 40, image: ../../specs/images/fruit.jpg}
optimize:
  seed: 1
allow_outside: true   # the images are the example specs' own (specs/images)
