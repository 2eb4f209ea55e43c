"""The coordinator's state machine under a fake transport and a fake clock (no Zenoh, no processes).

Each test drives ``Coordinator.on_message``, ``on_liveliness`` and ``tick(now)`` as the main
loop does and checks what it sends, what it counts and which phase it is in.  The subsystems'
estimates come from the same row-partitioned filters the subsystem services run
(:func:`odfdist.filters.distributed.build_plan`), so a completed run must match the
coordinator's own centralized reference to rounding.
"""

from collections import Counter

import numpy as np
import pytest

from odfdist.filters.distributed import CentralizedReference, build_plan
from odfdist.runtime.transport import wire
from odfdist.runtime.services.coordinator import NUDGE_S, CheckKind, Coordinator, NullDashboard, Phase
from odfdist.runtime.transport.keys import Keys, subsystem_name
from odfdist.runtime.transport.service import LivelinessChange, Received
from odfdist.runtime.run.spec import RunSpec
from odfdist.runtime.transport.steptrace import StepTrace


class FakeTransport:
    """Records what the coordinator sends; counts rejections like a Service."""

    def __init__(self, run: str = "unit") -> None:
        self.run = run
        self.keys = Keys(run)
        self.rejected = Counter()
        self.sent: list[tuple[str, wire.Body, int]] = []
        self.logged = []
        self.trace = StepTrace("coordinator")

    def send(self, key, body, step):
        wire.encode(body, run=self.run, step=step, sender="coordinator")  # it must fit the schema
        self.sent.append((key, body, step))

    def log_rejection(self, item):
        self.logged.append(item)

    def controls(self):
        return [(b.command, step) for _, b, step in self.sent if isinstance(b, wire.Control)]


def received(body, step, sender, t_ns=1):
    return Received("key", wire.Message("unit", step, sender, t_ns, body, 0))


class Run:
    """A coordinator for a short paper-scenario run, with the subsystem filters beside it."""

    def __init__(self, steps=20, mode="fixed", **spec):
        self.spec = RunSpec(duration_s=steps / 10, rate_hz=10.0, mode=mode, **spec)
        self.config = self.spec.config()
        self.transport = FakeTransport()
        self.coord = Coordinator(self.transport, self.config, self.spec)
        scaled = self.config.system.scaled()
        self.plan = build_plan(scaled, self.config.subsystems, mode, 10.0, self.config.P0)
        self.rng = np.random.default_rng(3)
        self.N = self.config.system.measurement_scale
        self.now = 0.0
        self.coord.begin(self.now)

    def deliver(self, body, step, sender, t_ns=1):
        self.coord.on_message(received(body, step, sender, t_ns), self.now)

    def ready_all(self):
        for name in self.coord.roster.expected:
            self.deliver(wire.Status(wire.ServiceState.READY, 1, {}), 0, name)

    def tick(self, dt=0.01):
        self.now += dt
        return self.coord.tick(self.now)

    def estimates(self, z_scaled):
        """What every subsystem filter publishes for one step, with its exchanges (its own advance and
        the contributions it sent), as a subsystem service computes it, in process; each then
        finishes its step with its neighbours' contributions."""
        subs = self.plan.subsystems
        out = []
        for i, s in enumerate(subs, start=1):
            xc = s.stacked(s.correction(s.innovation(z_scaled)))
            out.append(wire.Estimate(i, s.own_advance(xc), s.sent(xc)))
            s.after_send()
        for i, s in enumerate(subs):
            received_terms = [dict(subs[j].contributions(out[j].sent))[i] for j in sorted(s.inbound_from)]
            s.finish(out[i].own, received_terms)
        return out

    def step(self, k):
        z = self.rng.normal(size=self.config.system.n_measurements)
        self.deliver(wire.Measurement(z * self.N, k / 10), k, "source")
        for estimate in self.estimates(z):
            self.deliver(estimate, k + 1, subsystem_name(estimate.index))
        return self.tick()


def test_waits_for_every_service_then_starts():
    run = Run()
    run.tick()
    assert run.coord.phase is Phase.WAITING and run.transport.controls() == []
    run.ready_all()
    run.tick()
    assert run.coord.phase is Phase.RUNNING
    assert run.transport.controls() == [(wire.Command.START, 0)]


def test_a_service_that_never_reports_ready_fails_the_run_after_the_ready_timeout():
    run = Run(ready_timeout_s=5.0)
    run.deliver(wire.Status(wire.ServiceState.READY, 1, {}), 0, "source")
    run.tick(4.0)
    assert run.coord.phase is Phase.WAITING
    run.tick(1.5)
    assert run.coord.phase is Phase.FAILED
    assert "subsystem-1" in run.coord.error and "--ready-timeout-s" in run.coord.error


def test_a_complete_run_acknowledges_every_step_and_matches_the_centralized_filter():
    run = Run(steps=20)
    run.ready_all()
    run.tick()
    for k in range(20):
        assert run.step(k) == [k]
        # the states it assembled from the estimates are each subsystem's own, bit for bit
        for i, f in enumerate(run.plan.subsystems, start=1):
            assert run.coord.steps.checkpoints[i][0] == k + 1
            np.testing.assert_array_equal(run.coord.steps.checkpoints[i][1], f.x)
    assert run.coord.phase is Phase.COMPLETED
    acks = [step for command, step in run.transport.controls() if command is wire.Command.ACK]
    assert acks == list(range(20))
    report = run.coord.report((0, 0, 0), {})
    assert report["steps"] == 20 and report["error"] is None and report["phase"] == "completed"
    assert report["max_rel_diff"] < 1e-12


def test_duplicate_late_and_out_of_range_messages_are_counted_and_never_used():
    run = Run(steps=500)
    run.ready_all()
    run.tick()
    z = run.rng.normal(size=2)
    run.deliver(wire.Measurement(z * run.N, 0.0), 0, "source")
    run.deliver(wire.Measurement(z * run.N, 0.0), 0, "source")              # duplicate for step 0
    xs = run.estimates(z)
    run.deliver(xs[0], 1, "subsystem-1")
    run.deliver(xs[0], 1, "subsystem-1")                                     # duplicate estimate
    run.deliver(xs[1], 1, "subsystem-1")                                     # index 2 from subsystem-1
    run.deliver(wire.Estimate(2, xs[1].own[:-1], xs[1].sent), 1, "subsystem-2")   # wrong shape
    run.deliver(wire.Estimate(2, xs[1].own, xs[1].sent[:-1]), 1, "subsystem-2")   # wrong shape
    run.deliver(wire.Measurement(z * run.N, 0.0), 10**6, "source")           # far beyond the run
    run.deliver(wire.Measurement(z * run.N, 0.0), 300, "source")             # beyond the step window
    run.deliver(xs[1], 1, "subsystem-2")
    assert run.tick() == [0]
    run.deliver(wire.Measurement(z * run.N, 0.0), 0, "source")              # late: step 0 is done
    assert run.transport.rejected == Counter({"duplicate": 2, "field": 3, "step": 1, "window": 1, "late": 1})
    assert run.coord.phase is Phase.RUNNING and run.coord.integrity == []
    # the centralized estimator on the one measurement that was taken, computed apart
    reference = CentralizedReference(run.coord.parts, run.config.P0, K=run.coord.K_fixed)
    np.testing.assert_allclose(run.coord.steps.contracted_at(1), reference.step(z), rtol=0, atol=1e-14)


def test_a_step_without_progress_is_nudged_then_fails_after_the_step_timeout():
    run = Run(steps=5, step_timeout_s=2.0)
    run.ready_all()
    run.tick()
    run.step(0)
    assert run.transport.sent[-1][0] == run.coord.svc.keys.ack   # the ack of a step: only the source's key
    sent = len(run.transport.controls())
    run.tick(NUDGE_S + 0.01)
    assert run.transport.controls()[sent:] == [(wire.Command.START, 1)]  # the step under way, started again
    assert run.transport.sent[-1][0] == run.coord.svc.keys.control       # on the key every service hears
    assert run.coord.pacing.nudges == 1
    run.tick(0.01)                                                      # not again at once
    assert run.coord.pacing.nudges == 1
    for _ in range(10):
        run.tick(0.3)
    assert run.coord.phase is Phase.FAILED and "--step-timeout-s" in run.coord.error


def test_a_lost_service_pauses_the_run_and_its_return_resumes_it():
    run = Run(steps=6, recover_timeout_s=10.0)
    run.ready_all()
    run.tick()
    for name in run.coord.roster.expected:
        run.coord.on_liveliness(LivelinessChange(f"odf/unit/alive/{name}", True), run.now)
    run.step(0)
    run.coord.on_liveliness(LivelinessChange("odf/unit/alive/subsystem-2", False), run.now)
    assert run.coord.phase is Phase.PAUSED
    run.tick(3.0)
    assert run.coord.phase is Phase.PAUSED           # no nudges, no time-out while paused
    run.coord.on_liveliness(LivelinessChange("odf/unit/alive/subsystem-2", True), run.now)
    run.tick()
    assert run.coord.phase is Phase.RUNNING
    assert run.transport.controls()[-1] == (wire.Command.START, 1)   # everyone repeats step 1
    assert run.coord.roster.recoveries[0]["service"] == "subsystem-2"
    assert run.coord.roster.recoveries[0]["paused_s"] == pytest.approx(3.01)
    for k in range(1, 6):
        run.step(k)
    assert run.coord.phase is Phase.COMPLETED


def test_a_lost_service_that_does_not_return_fails_the_run():
    run = Run(steps=6, recover_timeout_s=2.0)
    run.ready_all()
    run.tick()
    run.coord.on_liveliness(LivelinessChange("odf/unit/alive/source", True), run.now)
    run.coord.on_liveliness(LivelinessChange("odf/unit/alive/source", False), run.now)
    run.tick(2.5)
    assert run.coord.phase is Phase.FAILED and "source" in run.coord.error


def test_without_recovery_a_lost_service_fails_the_run_at_once():
    run = Run(steps=6, recover_timeout_s=0.0)
    run.ready_all()
    run.tick()
    run.coord.on_liveliness(LivelinessChange("odf/unit/alive/subsystem-1", False), run.now)
    assert run.coord.phase is Phase.FAILED and "subsystem-1 is gone" in run.coord.error


def test_a_report_without_completed_steps_compares_nothing():
    run = Run(steps=5, ready_timeout_s=1.0)
    run.tick(2.0)
    report = run.coord.report((0, 0, 0), {})
    assert report["phase"] == "failed" and report["steps"] == 0
    assert report["max_rel_diff"] is None and report["max_abs_diff"] is None


def test_service_counters_that_are_not_counts_do_not_break_the_report():
    run = Run(steps=5)
    run.deliver(wire.Status(wire.ServiceState.DONE, 1, {"sent_messages": "many", "rejected": {"x": "y"},
                                                        "sent_bytes": -5}), 0, "source")
    report = run.coord.report((3, 3, 30), {})
    assert report["messages"] == 3 and report["bytes"] == 30 and report["rejected"] == {"x": 0}


def test_the_null_dashboard_takes_every_call_the_coordinator_makes():
    run = Run(steps=3)
    assert isinstance(run.coord.dashboard, NullDashboard)
    # nothing needs the covariance as the run goes: the check is made after it, no reference beside it
    assert run.coord.check is CheckKind.AFTER and run.coord.steps.reference is None
    run.ready_all()
    run.tick()
    for k in range(3):
        run.step(k)
    assert run.coord.phase is Phase.COMPLETED


@pytest.mark.parametrize("forge", ["measurement", "estimate", "late measurement"])
def test_two_different_messages_for_the_same_step_fail_the_run_as_an_integrity_error(forge):
    """A forgery racing the genuine message: not 'first one wins' but an alarm."""
    run = Run(steps=5)
    run.ready_all()
    run.tick()
    z = run.rng.normal(size=2)
    run.deliver(wire.Measurement(z * run.N, 0.0), 0, "source")
    xs = run.estimates(z)
    run.deliver(xs[0], 1, "subsystem-1")
    if forge == "measurement":
        run.deliver(wire.Measurement(z * run.N * 2, 0.0), 0, "source")
    elif forge == "estimate":
        run.deliver(wire.Estimate(1, xs[0].own, xs[0].sent * 2), 1, "subsystem-1")
    else:
        run.deliver(xs[1], 1, "subsystem-2")
        run.tick()
        assert run.coord.step == 1
        run.deliver(wire.Measurement(z * run.N + 3.0, 0.0), 0, "source")
    assert run.coord.phase is Phase.FAILED and "integrity error" in run.coord.error
    report = run.coord.report((0, 0, 0), {})
    assert report["integrity_errors"] and report["rejected"]["conflict"] == 1


def test_the_report_holds_the_final_estimate_by_state_name():
    run = Run(steps=3)
    run.ready_all()
    run.tick()
    for k in range(3):
        run.step(k)
    report = run.coord.report((0, 0, 0), {})
    names = run.config.system.state_names
    assert list(report["final_estimate"]) == list(names)
    np.testing.assert_allclose(list(report["final_estimate"].values()),
                               run.coord.steps.contracted_at(3) * run.config.system.state_scale)


def test_the_state_survives_a_restart_and_refuses_damage_and_finished_runs(tmp_path):
    from odfdist.runtime.transport.service import ServiceError

    def fresh():
        transport = FakeTransport()
        spec = RunSpec(duration_s=0.6, rate_hz=10.0)
        return Coordinator(transport, spec.config(), spec, state_dir=tmp_path)

    run = Run(steps=6)
    run.coord = Coordinator(run.transport, run.config, run.spec, state_dir=tmp_path)
    run.coord.begin(run.now)
    run.ready_all()
    run.tick()
    for k in range(3):
        run.step(k)
    again = fresh()
    assert again.resume() and again.step == 3
    assert again.steps.log.rows == 3   # the after-run check's log holds the steps before the restart
    assert not list(tmp_path.glob("*.pkl"))                   # no pickle anywhere
    state = tmp_path / "state.bin"
    blob = state.read_bytes()
    state.write_bytes(blob[:-10] + bytes(10))                 # damaged
    with pytest.raises(ServiceError, match="damaged"):
        fresh().resume()
    state.write_bytes(blob[: len(blob) // 2])                 # truncated
    with pytest.raises(ServiceError, match="damaged"):
        fresh().resume()
    state.write_bytes(blob)
    other = Coordinator(FakeTransport(), RunSpec(duration_s=0.6, rate_hz=10.0, seed=2).config(),
                        RunSpec(duration_s=0.6, rate_hz=10.0, seed=2), state_dir=tmp_path)
    with pytest.raises(ServiceError, match="another configuration"):   # another run's state
        other.resume()
    for k in range(3, 6):
        run.step(k)
    assert run.coord.phase is Phase.COMPLETED
    with pytest.raises(ServiceError, match="finished run"):
        fresh().resume()


def test_a_steps_latency_splits_at_the_estimate_that_arrived_last(monkeypatch):
    """The latency's three parts are the intervals the last-arriving estimate marks: from the
    measurement's publishing to that estimate's sending, its trip to the main loop, then the
    coordinator's own work; they sum to the latency (times in ns, the hosts' clock)."""
    import odfdist.runtime.services.coordinator.steps as coordinator_module

    clock = [0]
    monkeypatch.setattr(coordinator_module.time, "time_ns", lambda: clock[0])
    run = Run(steps=10)
    run.ready_all()
    run.tick()
    z = run.rng.normal(size=run.config.system.n_measurements)
    run.deliver(wire.Measurement(z * run.N, 0.0), 0, "source", t_ns=1_000_000)
    first, second = run.estimates(z)
    # subsystem 1 sent later (1.4 ms) but arrived first (1.5 ms); subsystem 2, sent at 1.2 ms, arrived last
    clock[0] = 1_500_000
    run.deliver(first, 1, subsystem_name(1), t_ns=1_400_000)
    clock[0] = 1_900_000
    run.deliver(second, 1, subsystem_name(2), t_ns=1_200_000)
    clock[0] = 2_050_000
    assert run.tick() == [0]
    parts = run.coord.steps.records.latency_parts_summary()
    assert parts == pytest.approx({"to_last_estimate": 0.2, "estimate_trip": 0.7, "coordinator": 0.15}, abs=1e-12)
    assert run.coord.steps.records.latency_summary()["median"] == pytest.approx(sum(parts.values()), abs=1e-12)
    assert run.coord.report((0, 0, 0), {})["latency_parts_ms"] == parts


def test_the_records_stay_bounded_however_long_the_run():
    """A run of 10^9 steps builds a coordinator whose records are a few hundred rows."""
    spec = RunSpec(duration_s=1e8, rate_hz=10.0)
    coord = Coordinator(FakeTransport(), spec.config(), spec)
    assert coord.steps.records.contracted.shape[0] < 1000 and coord.config.steps == 10**9


@pytest.mark.parametrize("design", ["paper", "structured", "weighted"])
def test_the_coordinator_checks_against_the_designs_own_gain(design):
    """The gain the coordinator holds the run to is the design's (filters.structured.odf_designs,
    computed independently on the natural system), in scaled coordinates."""
    from odfdist.filters.structured import odf_designs
    from odfdist.model.scenario import load_scenario

    run = Run(design=design)
    sc = load_scenario("paper")
    system = sc.system()
    K = odf_designs(system, sc.decomposition_states("odf"), (design,))[design].filter.K
    S, N = system.state_scale, system.measurement_scale
    if design == "structured":
        # two descents (the coordinator's in scaled coordinates, this one on the natural system)
        # that each stop where an iteration lowers tr P by under 1e-12 relative: near the optimum the
        # cost is quadratic in the gain, so the gains agree to about sqrt(1e-12) of their scale and
        # their costs to about 1e-12 (an element a millionth of the largest may differ more)
        from odfdist.filters.lyapunov import fixed_gain_error_covariance

        K_run = run.coord.K_fixed * S[:, None] / N[None, :]
        assert np.abs(K_run - K).max() <= 1e-6 * np.abs(K).max()
        cost = [np.trace(fixed_gain_error_covariance(system.A, k, system.C, system.W, system.R).P / np.outer(S, S))
                for k in (K_run, K)]
        assert abs(cost[0] - cost[1]) <= 1e-10 * cost[1]
    else:
        assert np.allclose(run.coord.K_fixed, K * N[None, :] / S[:, None], rtol=1e-6, atol=1e-12)
    assert run.coord.steps.K_fixed is run.coord.K_fixed   # what the after-run check's reference applies


def test_a_subsystem_restarted_during_the_gain_phase_is_asked_again():
    """A subsystem that restarts (a new pid) before its gain reply came is sent the phase's request
    again; one that repeats its ready status (the same pid) while it solves is not."""
    run = Run(steps=5)
    for name in run.coord.roster.expected:
        run.deliver(wire.Status(wire.ServiceState.READY, 1, {"gain_pending": True}), 0, name)
    run.tick()
    assert run.coord.phase is Phase.GAINS
    requests = lambda: [key for key, body, _ in run.transport.sent if isinstance(body, wire.GainRequest)]  # noqa: E731
    keys = run.coord.svc.keys
    assert requests() == [keys.gain_request(1), keys.gain_request(2)]
    run.deliver(wire.Status(wire.ServiceState.READY, 1, {"gain_pending": True}), 0, "subsystem-1")
    assert len(requests()) == 2
    run.deliver(wire.Status(wire.ServiceState.READY, 7, {"gain_pending": True}), 0, "subsystem-2")
    assert requests()[2:] == [keys.gain_request(2)]


def test_the_after_run_check_finds_a_contracted_estimate_off_the_centralized_one():
    """--check every without anything that needs the covariance as the run goes: each step's z_k and
    x^_(k+1) are logged and the centralized trajectory runs over them after the stepping.  An estimate
    altered by 1e-6 at one step (the subsystems' own filters go on unaltered) shows there, and only
    there; the unaltered run is exact at every step."""
    clean, altered = Run(steps=12), Run(steps=12)
    for run, bump_at in ((clean, None), (altered, 7)):
        run.ready_all()
        run.tick()
        for k in range(12):
            z = run.rng.normal(size=run.config.system.n_measurements)
            run.deliver(wire.Measurement(z * run.N, k / 10), k, "source")
            for estimate in run.estimates(z):
                if k == bump_at and estimate.index == 1:
                    estimate = wire.Estimate(1, estimate.own + 1e-6, estimate.sent)
                run.deliver(estimate, k + 1, subsystem_name(estimate.index))
            run.tick()
        assert run.coord.phase is Phase.COMPLETED and run.coord.steps.checked == 0   # nothing compared in the run
    clean_report, altered_report = (r.coord.report((0, 0, 0), {}) for r in (clean, altered))
    for report in (clean_report, altered_report):
        assert report["check"]["when"] == "after" and report["check"]["steps_checked"] == 12
    assert clean_report["max_rel_diff"] < 1e-12
    assert altered_report["max_abs_diff"] > 1e-7


def test_the_check_log_holds_every_row_and_a_resumed_coordinator_keeps_the_steps_before_it(tmp_path):
    from odfdist.runtime.services.coordinator.check import CheckLog

    rng = np.random.default_rng(0)
    rows = [(rng.normal(size=3), rng.normal(size=5)) for _ in range(2500)]   # more than one chunk
    log = CheckLog(5, 3, tmp_path)
    for z, x in rows:
        log.append(z, x)
    log.flush()
    again = CheckLog(5, 3, tmp_path)   # a restarted coordinator's
    assert again.rows == 2500 and again.truncate(2000) and not again.truncate(2001)
    read = [(z, x) for zb, xb in again.chunks() for z, x in zip(zb, xb)]
    assert len(read) == 2000
    for (z, x), (z_read, x_read) in zip(rows, read):
        np.testing.assert_array_equal(z, z_read)
        np.testing.assert_array_equal(x, x_read)


def test_the_check_is_made_beside_the_run_only_where_the_covariance_is_needed_as_it_goes():
    assert CheckKind.of(1, covariance_in_run=False) is CheckKind.AFTER
    assert CheckKind.of(1, covariance_in_run=True) is CheckKind.BESIDE
    assert CheckKind.of(10, covariance_in_run=True) is CheckKind.SAMPLED
    assert CheckKind.of(0, covariance_in_run=True) is CheckKind.OFF


def test_the_report_gives_every_process_cpu_a_step_and_never_trusts_a_bad_figure():
    """Each service's final status carries its CPU while stepping and its steps (service.SteppingCpu):
    the report divides them (ms a step) and sums them only when every one is a figure; a negative,
    a string or a missing one is None, never a number made up."""
    run = Run(steps=4)
    run.ready_all()
    run.tick()
    for k in range(4):
        run.step(k)
    names = run.coord.roster.expected
    figures = {name: {"stepping_cpu_s": 0.004 * (i + 1), "stepping_steps": 4} for i, name in enumerate(names)}
    for name, detail in figures.items():
        run.deliver(wire.Status(wire.ServiceState.DONE, 1, detail), 0, name)
    step = run.coord.report((0, 0, 0), {})["speedup"]["step"]
    for name, detail in figures.items():
        assert step["process_cpu_ms"][name] == pytest.approx(1e3 * detail["stepping_cpu_s"] / 4)
    coordinator_ms = step["process_cpu_ms"]["coordinator"]
    assert coordinator_ms is not None and coordinator_ms >= 0
    assert step["all_processes_cpu_ms"] == pytest.approx(coordinator_ms + sum(1e3 * d["stepping_cpu_s"] / 4
                                                                              for d in figures.values()))
    for bad in (-1.0, "0.1", None):
        run.deliver(wire.Status(wire.ServiceState.DONE, 1, {"stepping_cpu_s": bad, "stepping_steps": 4}), 0, names[1])
        step = run.coord.report((0, 0, 0), {})["speedup"]["step"]
        assert step["process_cpu_ms"][names[1]] is None and step["all_processes_cpu_ms"] is None


COORDINATOR_SETUP = """
import json, sys
sys.path.insert(0, sys.argv[1])
from tests.runtime.test_coordinator import FakeTransport
from odfdist.runtime.run.spec import RunSpec
from odfdist.runtime.services.coordinator import Coordinator
spec = RunSpec(system="chain:n=400,k=8", mode="fixed", check_every=10, duration_s=1.0)
Coordinator(FakeTransport(), spec.config(), spec)
print(json.dumps(sorted(m for m in sys.modules if m.startswith("scipy.linalg"))))
"""


def test_a_large_fixed_mode_coordinator_loads_no_scipy_linalg():
    """The coordinator of a large system in fixed mode (its decomposition, the full model's Phi and
    M by doubling, every subsystem's gain by the doubling algorithm) in numpy alone: scipy.linalg and
    the BLAS it brings are 29 MB of resident memory, most of what kept it above 150 MB at n = 800."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", COORDINATOR_SETUP, str(root)], capture_output=True, text=True,
                         check=True, cwd=root).stdout
    assert json.loads(out) == []
