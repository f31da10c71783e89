"""POV-Ray validation: POV-Ray run safely (povrun) and the emitted scene's renders compared with
the exact renders (views)."""
