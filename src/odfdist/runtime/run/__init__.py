"""The run: its specification (spec: RunSpec, ImuSpec, ...), the configuration the coordinator
serves (runconfig), the coordinator's event stream (events), and launch, which starts and
supervises the services and reads their report.  spec, runconfig and events import no service;
launch imports them all."""
