// tiny.scad - Parallax 0.1.0 heightfield of 3 x 2 coloured bars.
// Generated file: edit the Customizer parameters, not the data arrays.
// Frame (geometry.md): millimetres, x right, y away from the front viewer, z up;
// base bottom at z = 0, footprint x in [0, 6], y in [0, 4].
// Bar (r, c) is x in [c*w, (c+1)*w], y in [(NY-1-r)*w, (NY-r)*w], z in [base, base + h].
// One STL per filament: set `part` (Customizer or `openscad -D part=K -o part.stl`).

/* [Geometry] */
// Bar width in mm (design: 2)
bar_width = 2; // [0.05:0.01:20]
// Base plate thickness in mm (design: 1.5)
base_thickness = 1.5; // [0.2:0.1:20]
// Multiplier applied to every bar height and side-segment z
height_scale = 1; // [0.1:0.05:4]

/* [Part] */
// What to show or export
part = -1; // [-1:all, -2:base, -3:bars, 0:filament_0_ff0000, 1:filament_1_00ff00, 2:filament_2_ffffff]

/* [Hidden] */
NX = 3;
NY = 2;
// Palette index of the base plate colour, or -2 when it is not a palette colour
BASE_PART = 2;
BASE_COLOR = [1, 1, 1];
// Colour table: sRGB in [0, 1]
COLORS = [
  [1, 0, 0],
  [0, 1, 0],
  [1, 1, 1]
];
// Palette index of each colour-table entry (-1: full colour, not a filament)
COLOR_PART = [0, 1, 2];
// H[r][c]: bar height in mm above the base top; row 0 is the far edge (largest y)
H = [
  [1, 2.5, 0.75],
  [3, 1.25, 2]
];
// K[r][c]: colour-table index of bar (r, c); -1 = drawn from PIECES (side segments)
K = [
  [0, -1, 0],
  [-1, 1, 2]
];
// Bars with coloured side segments, split into boxes that tile the bar exactly:
// [r, c, u0, v0, u1, v1, z0, z1, k]; u, v in bar widths from the bar's (x, y) corner,
// z in mm above the base top (before height_scale), k a colour-table index
PIECES = [
  [0, 1, 0, 0, 1, 1, 0, 0.5, 1],
  [0, 1, 0, 0, 1, 0.05, 0.5, 1.5, 2],
  [0, 1, 0, 0.05, 1, 1, 0.5, 1.5, 1],
  [0, 1, 0, 0, 1, 1, 1.5, 2.5, 1],
  [1, 0, 0.95, 0, 1, 1, 0, 1, 0],
  [1, 0, 0, 0, 0.95, 1, 0, 1, 1],
  [1, 0, 0, 0, 1, 1, 1, 3, 1]
];

function shown(k) = part == -1 || part == -3 || COLOR_PART[k] == part;

module base() {
  color(BASE_COLOR) cube([NX * bar_width, NY * bar_width, base_thickness]);
}

module bar(r, c, h, k) {
  translate([c * bar_width, (NY - 1 - r) * bar_width, base_thickness])
    color(COLORS[k]) cube([bar_width, bar_width, h * height_scale]);
}

module piece(p) {
  translate([(p[1] + p[2]) * bar_width, (NY - 1 - p[0] + p[3]) * bar_width,
             base_thickness + p[6] * height_scale])
    color(COLORS[p[8]])
      cube([(p[4] - p[2]) * bar_width, (p[5] - p[3]) * bar_width, (p[7] - p[6]) * height_scale]);
}

if (part == -1 || part == -2 || part == BASE_PART) base();
for (r = [0:NY - 1], c = [0:NX - 1])
  if (K[r][c] >= 0 && shown(K[r][c])) bar(r, c, H[r][c], K[r][c]);
for (p = PIECES)
  if (shown(p[8])) piece(p);
