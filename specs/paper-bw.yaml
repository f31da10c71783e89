# The paper's two-view black/white case: a sun seen from the +x side, a moon from the -x side.
name: paper-bw
surface:
  size_mm: [32, 32]        # 32 x 32 bars of 1 mm
  bars: [32, 32]
  height_mm: [0.1, 4.0]
  base_mm: 1.0
views:
  - name: sun
    azimuth: 0
    elevation: 45
    image: images/sun.png
  - name: moon
    azimuth: 180
    elevation: 45
    image: images/moon.png
optimize:
  seed: 0
  effort: normal
quality:
  min_psnr: 15             # CI gate: fail the build if a view falls below 15 dB
