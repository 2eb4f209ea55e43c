"""Gain-synthesis benchmarks: the bench (``synthesis``), which drives the subsystem services
(``odfdist subsystem --gains-only``) as its workers.  Built on the runtime; nothing below imports it."""
