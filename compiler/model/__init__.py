"""What a design is, read by every other package: the frame (geometry), the optimiser's problem
(problem), the design record (design), the viewing model's record (viewing), colours, PNG bytes,
and the one table of output paths (outputs)."""
