# Two ArUco markers (DICT_4X4_50, ids 7 and 23) that a phone can read from the front and from
# behind.  8 x 8 marker cells (quiet zone included) of 4 bars each.  The two views face
# opposite sides of every bar, so each bar carries a ridge whose two faces are turned toward
# them (surface.shape: ridges, issue 22) and each view sees the faces painted for it.
name: aruco-markers
surface:
  size_mm: [48, 48]
  bars: [32, 32]
  height_mm: [0.3, 5.0]
  base_mm: 1.0
  shape: ridges
views:
  - name: id7
    azimuth: 270
    elevation: 40
    image: images/aruco-7.png
  - name: id23
    azimuth: 90
    elevation: 40
    image: images/aruco-23.png
optimize:
  seed: 0
  effort: normal
outputs: [scad, 3mf, stl, obj, pov]   # no STEP: 3000+ side segments take a minute in OCP
