"""Run files converted for other tools (Foxglove)."""
