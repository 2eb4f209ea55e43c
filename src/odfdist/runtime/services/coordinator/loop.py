"""``odfdist coordinator``'s process: the Zenoh side of the :class:`~.machine.Coordinator`.

* Serves the run configuration on ``odf/<run>/config`` and each subsystem's own (queryables
  polled from the main loop, so no Zenoh call is made inside a callback: :mod:`.queries`).
* Waits for the source and every subsystem to report ready, then publishes ``start``.
* Every step: takes each subsystem's estimate, contracts (x^ = V x~) and acknowledges
  (:class:`~.steps.StepAssembler`); the check against the centralized filter, the dashboard,
  the attitude and the progress lines stay off that path (:mod:`.check`).
* Watches liveliness: a service that disappears pauses the run until it comes back (or
  ends it after ``--recover-timeout-s``); a step that makes no progress is nudged (the last
  control message repeated) and ends the run after ``--step-timeout-s``.
* At the end checks the run (the after-run check), times the centralized step, publishes
  ``stop``, collects every service's counters and writes the report.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ...transport import wire
from ...run.events import DashboardEvent, ProgressEvent, emit
from ...transport.keys import receivers_of, subsystem_name
from ...transport.service import LivelinessChange, Received, Service, ServiceError, open_service
from ...run.spec import RunSpec
from ...transport.options import ServiceOptions
from .machine import Coordinator, Phase
from .queries import QUERY_POLL_S, Replies, serve_queries
from .roster import STATUS_MAX_BYTES

log = logging.getLogger("odfdist")
COLLECT_S = 5.0  # after stop, wait this long for the services' final counters
PROGRESS_S = 0.5  # a progress line on stdout this often
DRAIN_MAX = 64    # messages taken from the inbox at most before the steps they allow are completed


@dataclass
class RunContext:
    """What one coordinator process runs with: its session and service, the options and the run's
    specification and configuration, the stop signal, and its optional parts (the dashboard's
    state, an IMU run's prepared log, the centralized process, the attitude's publisher)."""

    session: object
    svc: Service
    options: ServiceOptions
    spec: RunSpec
    config: object
    stop_event: threading.Event
    dashboard: object = None
    prepared: object = None
    centralized: object = None
    attitude_out: object = None


def run_coordinator(session, options: ServiceOptions, spec: RunSpec, stop_event: threading.Event,
                    dashboard=None, prepared=None) -> int:
    """Run the coordinator until the run completes or fails; writes the report.

    dashboard: a DashboardState to record into (None: none); prepared: an IMU run's log as
    ``spec.imu.prepare`` gives it (None: made here).  Exit status 0 for a completed run, 3 for a
    run that failed (the report says why).
    """
    if spec.imu is not None and prepared is None:
        prepared = spec.imu.prepare()
    from ..reference import CentralizedError, CentralizedProcess

    config = spec.config(prepared)
    svc = Service("coordinator", options.run_id, session, stop_event, options.key)
    ctx = RunContext(session, svc, options, spec, config, stop_event, dashboard, prepared)
    ctx.centralized = CentralizedProcess(config)
    try:
        if spec.imu is not None:
            from ...transport.attitudeout import AttitudeOut
            from ..source import read_stream_info

            frame_id = read_stream_info(spec.imu.path).get("frame_id") or "imu_link" if spec.imu.live else "imu_link"
            ctx.attitude_out = AttitudeOut(session, svc.keys.attitude, spec.attitude_stream(), frame_id)
        return coordinate(ctx)
    except CentralizedError as exc:
        raise ServiceError(str(exc)) from None
    finally:
        if ctx.attitude_out is not None:
            ctx.attitude_out.close()
        ctx.centralized.close()


def _declare(ctx: RunContext, coord: Coordinator) -> None:
    """Subscriptions with size limits from the schema's shapes: an estimate holds at most the largest
    subsystem's states, what it sends and its gain, a status a few counters; anything larger is
    rejected before it is unpacked."""
    svc, m = ctx.svc, ctx.config.system.n_measurements
    svc.subscribe(svc.keys.status(), wire.Status, max_bytes=STATUS_MAX_BYTES)
    svc.subscribe(svc.keys.measurement, wire.Measurement, shapes=lambda: {"z": (m,)})
    largest = max(sub.n_states * (1 + len(sub.measurement_idx)) for sub in coord.dec.subsystems)
    sent = max(coord.steps.next_states.sent_sizes)
    svc.subscribe(svc.keys.estimate(), wire.Estimate, max_bytes=4096 + 8 * (largest + sent))
    svc.subscribe(svc.keys.gain_reply(), wire.GainReply, max_bytes=4096 + 8 * largest)
    svc.watch_liveliness()


def coordinate(ctx: RunContext) -> int:
    """The run from the services' ready to the report; exit status 0 (completed) or 3 (failed)."""
    svc, spec, config = ctx.svc, ctx.spec, ctx.config
    coord = Coordinator(svc, config, spec, ctx.dashboard, Path(spec.state_dir) if spec.state_dir else None,
                        ctx.prepared, ctx.centralized, ctx.attitude_out)
    resumed = coord.resume()
    replies = Replies(coord, wire.encode(config.message(), run=svc.run, step=0, sender="coordinator",
                                         key=ctx.options.key, receivers=receivers_of(svc.keys.config)))
    queryables = [(ctx.session.declare_queryable(svc.keys.config), replies.config),
                  (ctx.session.declare_queryable(svc.keys.subsystem_config()), replies.subsystem_config),
                  (ctx.session.declare_queryable(svc.keys.checkpoint("*")), replies.checkpoint)]
    _declare(ctx, coord)
    token = svc.declare_alive()
    coord.begin(time.monotonic(), resumed)
    _step_loop(ctx, coord, queryables)
    if not coord.finished:
        coord._fail(time.monotonic(), f"stopped by a signal at step {coord.step}")
    coord.settle()   # a live run's last samples, the after-run check: the stepping is over
    if coord.phase is Phase.COMPLETED:
        log.info("timing the centralized filter's step on the run's first %d measurements", len(coord.steps.timed_z))
        # the run is over and the services idle: the machine is the reference's
        coord.timings.after_run(coord.steps.timed_z, coord.K_fixed)
        coord.dashboard.speedup(coord.speedup())
    report = _finish(ctx, coord)
    token.undeclare()
    if coord.error:
        return 3
    log.info("done: %d steps, max rel diff %.3g, median latency %.3g ms", report["steps"], report["max_rel_diff"],
             report["latency_ms"]["median"] or float("nan"))
    return 0


def _step_loop(ctx: RunContext, coord: Coordinator, queryables: list) -> None:
    """Messages in, steps out, until the run is finished or stopped: the queries every QUERY_POLL_S,
    the inbox drained (a bundle's steps, then the steps it completes and one ack), a progress line
    every PROGRESS_S (launch reads them for its progress bar: runtime.run.events)."""
    svc, config = ctx.svc, ctx.config
    next_progress = next_queries = 0.0
    drained = 0
    end_requested = threading.Event()
    if coord.attitude is not None and coord.attitude.live is not None and threading.current_thread() is threading.main_thread():
        # launch's Ctrl-C on a live run: end at the last completed step and report what it had
        signal.signal(signal.SIGUSR1, lambda signum, frame: end_requested.set())
    while not ctx.stop_event.is_set() and not coord.finished:
        if end_requested.is_set():
            coord.end_now(time.monotonic(), "interrupted (Ctrl-C)")
            continue
        if time.monotonic() >= next_queries:   # not on every message: three polls of Zenoh a step otherwise
            for queryable, reply in queryables:
                serve_queries(queryable, reply, ctx.options.key)
            next_queries = time.monotonic() + QUERY_POLL_S
        item = svc.next_message(coord.wait_s)
        now = time.monotonic()
        if isinstance(item, Received):
            coord.on_message(item, now)
        elif isinstance(item, LivelinessChange):
            coord.on_liveliness(item, now)
        if item is not None and not svc.inbox.empty() and drained < DRAIN_MAX:
            drained += 1   # what has arrived first (a bundle's steps), then the steps it completes, one ack
            continue
        drained = 0
        coord.tick(now)
        if now > next_progress and coord.phase is not Phase.WAITING:
            emit(ProgressEvent(coord.step, config.steps, coord.phase.value, tuple(coord.waiting_for())))
            next_progress = now + PROGRESS_S
            if coord.dashboard.active:
                coord.dashboard.speedup(coord.speedup())


def _finish(ctx: RunContext, coord: Coordinator) -> dict:
    """Hold the dashboard, stop the services, collect their counters, write the report."""
    svc, spec = ctx.svc, ctx.spec
    hold_until = time.monotonic() + (spec.dashboard.hold_s if spec.dashboard and ctx.dashboard is not None else 0.0)
    while time.monotonic() < hold_until and not ctx.stop_event.is_set():
        item = svc.next_message(0.2)
        if isinstance(item, LivelinessChange):
            coord.on_liveliness(item, time.monotonic())
    svc.send(svc.keys.control, wire.Control(wire.Command.STOP), coord.step)
    end = time.monotonic() + COLLECT_S
    while time.monotonic() < end and not coord.roster.collected():
        item = svc.next_message(0.2)
        if isinstance(item, Received) and isinstance(item.message.body, wire.Status):
            coord.on_message(item, time.monotonic())
    report = coord.report((svc.sent_messages, svc.sent_puts, svc.sent_bytes), dict(svc.faults.counts))
    if coord.attitude is not None and not coord.error:
        coord.attitude.publish_final(coord.step, coord.steps.final_P)
    coord.dashboard.speedup(report["speedup"])
    text = json.dumps(report, indent=2)
    if spec.report_path:
        Path(spec.report_path).write_text(text)
    else:
        print(text)
    return report


def main(options: ServiceOptions, spec: RunSpec) -> int:
    from ..tuning import return_large_arrays

    if spec.motion is not None:   # a moving-base run: the alignment in motion, its gains the subsystems'
        from .motion import main as motion_main

        return motion_main(options, spec)
    return_large_arrays()   # the set-up's large temporaries do not stay resident for the run
    server = None
    prepared = spec.imu.prepare() if spec.imu is not None else None
    with open_service("coordinator", options) as (session, stop):
        state = None
        if spec.dashboard is not None:
            state, server = _dashboard(options, spec, prepared)
        try:
            return run_coordinator(session, options, spec, stop, state, prepared)
        finally:
            if server is not None:
                server.close()


def _dashboard(options: ServiceOptions, spec: RunSpec, prepared):
    """The dashboard's state and its server; the address on stdout (launch reads it)."""
    from ....model.alignment import state_units
    from ....model.scenario import load_scenario
    from ..dashboard import Dashboard, DashboardState, find_bench

    config = spec.config(prepared)
    names = list(config.system.state_names)
    limits = None
    units = {s: label for s, (_, label) in
             state_units(names, "si" if spec.imu else load_scenario(spec.scenario).units).items()}
    if spec.imu is not None:   # the attitude first, in degrees
        names = ["roll", "pitch", "heading"] + names
        units = {"roll": "deg", "pitch": "deg", "heading": "deg", **units}
        from ....imu.align import static_limits_deg

        lim = static_limits_deg(prepared)
        limits = {"roll": lim["level"], "pitch": lim["level"], "heading": lim["heading"]}
    state = DashboardState(
        run_id=options.run_id, mode=config.mode, steps=config.steps, rate_hz=config.rate_hz,
        state_names=names, measurement_names=config.system.measurement_names, state_units=units,
        subsystems={subsystem_name(i + 1): s for i, s in enumerate(config.subsystems)},
        bench_path=find_bench(spec.dashboard.bench_json), limits=limits)
    server = Dashboard(state, spec.dashboard.host, spec.dashboard.port)
    emit(DashboardEvent(f"http://{spec.dashboard.host}:{server.port}/"))
    return state, server
