"""Introspection tools: what is live on the bus, what a run file holds."""
