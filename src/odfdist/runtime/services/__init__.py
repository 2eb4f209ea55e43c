"""The services: the router, the measurement source, the subsystem filters and the coordinator
(coordinator/, with its gain phase, centralized reference, records, state file, report and
dashboard), and the process tuning they share.  They run over the transport and read the run's
description (run.spec, run.runconfig, run.events), never launch."""
