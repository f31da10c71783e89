"""FDM prints: the band model (bands), filament lists (filaments), exact band and palette fits
for fixed heights (bandfit), a banded print's slots, colour changes and print.md (printing), and
the calibration card (card)."""
