"""Benchmark: what a distributed step costs each service's own thread, without the transport.

    python benchmarks/step_compute.py [--system chain:n=400,k=8] [--check 10] [--steps 2000] [--json]

In one process, on the run's own objects: the coordinator (``Coordinator`` behind a transport
that only encodes what it sends, as the fake clock's unit tests drive it) and every subsystem
service (``SubsystemService`` on a ``Service`` whose session only records its puts), stepped
as a run steps them: each message encoded and sealed by its sender and opened and decoded by
its receiver, the exchanges handed to the neighbours, the estimates (single or bundled) to the
coordinator.  Prints each side's thread CPU a step, ms, warm (after 200 steps of warm-up): a
run's services pay this and, cold after each wake-up, about twice it, plus the transport
(benchmarks/process_cpu.py measures a live run's).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from odfdist.errors import OdfdistError
from odfdist.runtime.transport import wire
from odfdist.runtime.services.coordinator import Coordinator
from odfdist.runtime.transport.keys import Keys
from odfdist.runtime.run.runconfig import SubsystemSetup, subsystem_configs
from odfdist.runtime.transport.faults import RecordedPuts
from odfdist.runtime.transport.service import Received, Service
from odfdist.runtime.run.spec import RunSpec
from odfdist.runtime.transport.steptrace import StepTrace

RUN = "bench"
KEY = b"k" * 32     # one shared run key: every message sealed and opened, as in a run
WARM_UP = 200
MODE = "time-varying"   # a fixed-mode step is a subset of this arithmetic (its gain phase is not simulated)


class CoordinatorTransport:
    """What the coordinator sends, encoded and sealed (and dropped), its rejections counted."""

    def __init__(self) -> None:
        self.run, self.keys, self.key, self.rejected = RUN, Keys(RUN), KEY, Counter()
        self.trace = StepTrace("coordinator")   # records nothing unless ODFDIST_TRACE_DIR is set

    def send(self, key, body, step):
        wire.encode(body, run=RUN, step=step, sender="coordinator", key=KEY)

    def log_rejection(self, item):
        pass


def opened(payload: bytes, expect) -> list[wire.Message]:
    parts = wire.unbundle(payload, 1 << 20) if wire.is_bundle(payload) else [payload]
    return [wire.decode(p, run=RUN, expect=expect, key=KEY) for p in parts]


def main() -> None:
    from odfdist.runtime.services.subsystem import SubsystemService

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--system", default=None, help="a linear system (chain:n=N,k=K, a TOML); default the paper scenario")
    ap.add_argument("--check", type=int, default=1, help="compare every N-th step with the centralized filter "
                    "(1: its whole trajectory, after the stepping, as launch's --check every)")
    ap.add_argument("--steps", type=int, default=2000, help="steps timed after the warm-up (at least 10)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.steps < 10:
        ap.error(f"--steps: {args.steps} (at least 10)")
    if args.check < 1:
        ap.error(f"--check: {args.check} (at least 1)")
    steps = WARM_UP + args.steps
    try:
        spec = RunSpec(system=args.system, mode=MODE, duration_s=steps / 10.0, rate_hz=10.0,
                       check_every=args.check)
        config = spec.config()
    except OdfdistError as exc:
        raise SystemExit(f"step_compute.py: {exc}") from None
    coordinator = Coordinator(CoordinatorTransport(), config, spec)
    subs = []
    for c in subsystem_configs(coordinator.parts, config, coordinator.filters):
        setup = SubsystemSetup.from_message(opened(wire.encode(c, run=RUN, step=0, sender="coordinator", key=KEY),
                                                   wire.SubsystemConfig)[0])
        subs.append(SubsystemService(Service(f"subsystem-{setup.index}", RUN, RecordedPuts(), key=KEY), setup,
                                     setup.index))
    for name in coordinator.roster.expected:
        coordinator.on_message(Received("", wire.Message(RUN, 0, name, 1, wire.Status(wire.ServiceState.READY, 1, {}),
                                                         0)), 0.0)
    coordinator.tick(0.0)
    rng = np.random.default_rng(0)
    z = rng.normal(size=(steps, config.system.n_measurements)) * config.system.measurement_scale
    source = Service("source", RUN, RecordedPuts(), key=KEY)
    times = {"coordinator": 0.0, "subsystems": 0.0, "source": 0.0}

    def timed(side: str, work) -> None:
        t0 = time.thread_time()
        work()
        times[side] += time.thread_time() - t0

    def step(k: int) -> None:
        timed("source", lambda: source.send(source.keys.measurement, wire.Measurement(z[k], k / 10.0), k))
        (_, measurement), = source.session.puts
        source.session.puts.clear()
        for sub in subs:
            timed("subsystems", lambda: (sub.accept(opened(measurement, wire.Measurement)[0]), sub.progress()))
        for sub in subs:
            for key, payload in sub.svc.session.puts:
                if "/exchange/" in key:
                    to = subs[int(key.split("/")[3]) - 1]
                    timed("subsystems", lambda: [to.accept(m) for m in opened(payload, wire.Exchange)])
        for sub in subs:
            timed("subsystems", lambda: (sub.progress(), sub.svc.flush()))
        timed("coordinator", lambda: [coordinator.on_message(Received("", m), 0.0)
                                      for m in opened(measurement, wire.Measurement)])
        for sub in subs:
            for key, payload in sub.svc.session.puts:
                if "/estimate/" in key:
                    timed("coordinator", lambda: [coordinator.on_message(Received(key, m), 0.0)
                                                  for m in opened(payload, wire.Estimate)])
            sub.svc.session.puts.clear()
        timed("coordinator", lambda: coordinator.tick(0.0))

    for k in range(WARM_UP):
        step(k)
    times.update(dict.fromkeys(times, 0.0))
    for k in range(WARM_UP, steps):
        step(k)
    coordinator.steps.finish_check()   # --check 1: the whole trajectory, compared after the stepping (as a run does)
    if coordinator.step != steps or not coordinator.steps.checked or coordinator.steps.records.max_rel_diff > 1e-9:
        raise SystemExit(f"the in-process run went wrong: {coordinator.step} of {steps} steps, "
                         f"difference {coordinator.steps.records.max_rel_diff:.3g}")
    per_step = {side: 1e3 * t / args.steps for side, t in times.items()}
    per_step["each subsystem"] = per_step.pop("subsystems") / len(subs)
    out = {"system": args.system or "paper", "mode": MODE, "check_every": args.check, "subsystems": len(subs),
           "steps": args.steps,
           "ms_per_step": per_step, "max_rel_diff": coordinator.steps.records.max_rel_diff}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{out['system']}, {MODE}, {len(subs)} subsystems, checked every {args.check}: thread CPU a step, ms "
          "(warm, no transport; "
          f"{args.steps} steps, exact to {out['max_rel_diff']:.2g})")
    for side, ms in per_step.items():
        print(f"  {side:<15} {ms:.4f}")


if __name__ == "__main__":
    main()
