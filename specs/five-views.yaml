# Five views 72 degrees apart, each showing a digit; transparent corners do not count.
name: five-views
surface:
  size_mm: [32, 32]
  bars: [32, 32]
  height_mm: [0.2, 3.0]
  base_mm: 1.0
views:
  - {name: one, azimuth: 0, elevation: 55, image: images/digit-1.png}
  - {name: two, azimuth: 72, elevation: 55, image: images/digit-2.png}
  - {name: three, azimuth: 144, elevation: 55, image: images/digit-3.png}
  - {name: four, azimuth: 216, elevation: 55, image: images/digit-4.png}
  - {name: five, azimuth: 288, elevation: 55, image: images/digit-5.png}
optimize:
  seed: 0
  effort: normal
validate: {sweep: false}
