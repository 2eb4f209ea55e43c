"""Gain-synthesis benchmarks: the bench (``synthesis``), its gain-worker service and the process
settings for timed work (``tuning``).  Built on the runtime; nothing below imports it."""
