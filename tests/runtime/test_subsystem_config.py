"""A subsystem's own configuration: only its blocks travel, and the filter and gain it builds from
them are the ones the full plan gives."""

import numpy as np
import pytest

from odfdist.filters.distributed import build_subsystem, plan_parts
from odfdist.filters.gains import solve_or_explain
from odfdist.runtime.transport import wire
from odfdist.runtime.run.runconfig import SubsystemSetup, subsystem_configs
from odfdist.runtime.run.spec import RunSpec
from odfdist.runtime.services.subsystemgains import solve_gain


def received(parts, config, index):
    """Subsystem ``index``'s configuration as it arrives: encoded, tagged, decoded and checked."""
    key = b"k" * 32
    data = wire.encode(subsystem_configs(parts, config)[index - 1], run="r", step=0, sender="coordinator", key=key)
    msg = wire.decode(data, run="r", expect=wire.SubsystemConfig, key=key)
    return msg, SubsystemSetup.from_message(msg)


@pytest.mark.parametrize("mode", ["fixed", "time-varying"])
def test_the_filter_from_its_own_configuration_is_the_full_plans(mode):
    config = RunSpec(system="chain:n=40,k=4", mode=mode, duration_s=1.0).config()
    parts = plan_parts(config.system.scaled(), config.subsystems, mode, config.rate_hz)
    dec = parts["decomposition"]
    largest = max(max(sub.n_states, len(sub.measurement_idx)) for sub in dec.subsystems)
    assert largest < min(config.system.n_states, config.system.G.shape[1])
    for index in range(1, config.n_subsystems + 1):
        msg, setup = received(parts, config, index)
        # no matrix of the full system's size travels (not its n x n, nor the noise's p x p or
        # n_i x p): every matrix is a block of a subsystem's states and measurements
        arrays = [v for v in vars(msg.body).values() if isinstance(v, np.ndarray)]
        arrays += [wire.decode_array("model", v) for v in msg.body.model.values() if isinstance(v, dict)]
        arrays += [wire.decode_array("outbound", e[k]) for e in msg.body.outbound for k in (2, 3)]
        assert all(max(a.shape) <= largest for a in arrays if a.ndim == 2)
        want = build_subsystem(parts, index - 1, config.P0)
        got = setup.filter
        for name in ("state_idx", "meas_idx", "C_local", "Phi_local", "B_local", "inv_multiplicity",
                     "send_matrix", "advance_matrix"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
        assert got.inbound_from == want.inbound_from and got.send_slices == want.send_slices
        if mode == "time-varying":
            np.testing.assert_array_equal(got.kalman.P, want.kalman.P)
            np.testing.assert_allclose(got.kalman.model.Qd, want.kalman.model.Qd, rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(got.kalman.gain(), want.kalman.gain(), rtol=1e-12, atol=1e-15)
        else:
            # its own ARE on the model with the noise in state space (W = G Q G^T) gives the gain the
            # coordinator's solve of the full subsystem model does (the run checks it to 1e-9)
            reply = solve_gain(setup.model, f"subsystem {index}")
            own = solve_or_explain(parts["decomposition"].subsystem_model(index - 1), "x", method="auto").K
            np.testing.assert_allclose(reply.K, own, rtol=1e-10, atol=1e-14)


def test_a_configuration_whose_blocks_do_not_fit_is_rejected_naming_the_field():
    config = RunSpec(system="chain:n=40,k=4", mode="fixed", duration_s=1.0).config()
    parts = plan_parts(config.system.scaled(), config.subsystems, "fixed", config.rate_hz)
    good = subsystem_configs(parts, config)[1]
    for change, field in (({"Phi_local": np.zeros((3, 3))}, "Phi_local"), ({"meas_idx": [999]}, "meas_idx"),
                          ({"outbound": [[1, [0], wire.encode_array(np.zeros((2, 2))),
                                          wire.encode_array(np.zeros((2, 2)))]]}, "outbound")):
        bad = wire.SubsystemConfig(**{**vars(good), **change})
        msg = wire.decode(wire.encode(bad, run="r", step=0, sender="coordinator"), run="r")
        with pytest.raises(wire.WireError, match=field):
            SubsystemSetup.from_message(msg)


SUBSYSTEM_LIFE = """
import json, sys
import numpy as np
import odfdist.cli, odfdist.runtime.services.subsystem
from odfdist.runtime.transport import wire
from odfdist.runtime.run.runconfig import SubsystemSetup
from odfdist.runtime.services.subsystemgains import prepare_own_gain, solve_gain

setup = SubsystemSetup.from_message(wire.decode(open(sys.argv[1], "rb").read(), run="r"))
f = setup.filter
prepare_own_gain(setup.mode, f.n_states)
if setup.mode == "fixed":
    f.set_gain(solve_gain(setup.model, "subsystem 2").K)
for k in range(5):
    f.whole_step(np.ones(setup.n_measurements), [np.zeros(f.n_states)] * len(f.inbound_from))
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] == "scipy")))
"""


@pytest.mark.parametrize("system, mode, lapack", [("chain:n=40,k=4", "fixed", True),
                                                   ("chain:n=240,k=4", "fixed", False),
                                                   ("chain:n=40,k=4", "time-varying", False)])
def test_a_subsystem_loads_scipy_only_to_solve_a_small_are(system, mode, lapack, tmp_path):
    """A subsystem service's imports, its configuration, its gain and its steps load no scipy
    (scipy.linalg is 27 MB of a service's resident memory) in time-varying mode (it receives its
    discretized model and needs no matrix exponential) nor in fixed mode from DOUBLING_FROM_N
    states (the doubling algorithm is numpy alone); below, its own ARE loads LAPACK (Schur)."""
    import json
    import subprocess
    import sys

    from odfdist.filters.riccati import DOUBLING_FROM_N

    config = RunSpec(system=system, mode=mode, duration_s=1.0).config()
    parts = plan_parts(config.system.scaled(), config.subsystems, mode, config.rate_hz)
    message = subsystem_configs(parts, config)[1]
    if mode == "fixed":
        assert (len(message.state_idx) < DOUBLING_FROM_N) == lapack
    path = tmp_path / "config.bin"
    path.write_bytes(wire.encode(message, run="r", step=0, sender="coordinator"))
    out = subprocess.run([sys.executable, "-c", SUBSYSTEM_LIFE, str(path)], capture_output=True, text=True,
                         check=True).stdout
    loaded = json.loads(out)
    if lapack:
        assert "scipy.linalg" in loaded
    else:
        assert loaded == []


def two_subsystems():
    """The paper scenario's two time-varying subsystem services, each on a Service whose puts are
    recorded, and a source's Service to encode measurements."""
    from odfdist.runtime.transport.faults import RecordedPuts
    from odfdist.runtime.transport.service import Service
    from odfdist.runtime.services.subsystem import SubsystemService

    config = RunSpec(mode="time-varying", duration_s=10.0).config()
    parts = plan_parts(config.system.scaled(), config.subsystems, "time-varying", config.rate_hz)
    subs = []
    for index in (1, 2):
        _, setup = received(parts, config, index)
        subs.append(SubsystemService(Service(f"subsystem-{index}", "r", RecordedPuts()), setup, index))
    return config, subs


def deliver(sub, payload, expect):
    sub.accept(wire.decode(payload, run="r", expect=expect))


def exchange_round(subs):
    """Each subsystem's exchanges put so far, handed to its neighbour."""
    for sub in subs:
        for key, payload in sub.svc.session.puts:
            if "/exchange/" in key:
                deliver(subs[int(key.split("/")[3]) - 1], payload, wire.Exchange)
        sub.svc.session.puts[:] = [(k, p) for k, p in sub.svc.session.puts if "/exchange/" not in k]


def test_estimates_wait_for_a_bundle_only_while_measurements_are_queued():
    """Lock-step (no next measurement here): the estimate goes out at once, before the exchanges.
    Queued measurements: the estimates of BUNDLE_STEPS steps go out as one bundle, whose messages
    are each step's estimate; the exchanges go out every step, alone."""
    from odfdist.runtime.services.subsystem import BUNDLE_STEPS

    config, subs = two_subsystems()
    rng = np.random.default_rng(1)
    z = [wire.encode(wire.Measurement(rng.normal(size=config.system.n_measurements), 0.1 * k), run="r", step=k,
                     sender="source") for k in range(2 + BUNDLE_STEPS)]
    for sub in subs:
        deliver(sub, z[0], wire.Measurement)
        assert not sub.progress()                 # its exchanges out, its neighbour's not yet in
        keys = [key for key, _ in sub.svc.session.puts]
        assert keys[0] == sub.estimate_key and all("/exchange/" in key for key in keys[1:]) and len(keys) > 1
        assert not wire.is_bundle(sub.svc.session.puts[0][1]) and sub.svc.deferred == 0
        del sub.svc.session.puts[0]
        for k in range(1, 2 + BUNDLE_STEPS):      # now a queue of measurements
            deliver(sub, z[k], wire.Measurement)
    for held in range(1, BUNDLE_STEPS + 1):
        exchange_round(subs)
        for sub in subs:
            assert sub.progress() and not sub.progress()
            assert sub.svc.deferred == held % BUNDLE_STEPS
            assert all("/exchange/" in key for key, _ in sub.svc.session.puts) == (held < BUNDLE_STEPS)
    for sub in subs:
        (key, payload), = [(k, p) for k, p in sub.svc.session.puts if "/exchange/" not in k]
        assert key == sub.estimate_key and wire.is_bundle(payload)
        steps = [wire.decode(p, run="r", expect=wire.Estimate).step for p in wire.unbundle(payload, 4096)]
        assert steps == list(range(2, BUNDLE_STEPS + 2))   # x^_(k+1) of steps 1 .. BUNDLE_STEPS
