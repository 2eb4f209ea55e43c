"""Benchmark: per-step latency and traffic of the distributed ODF on loopback.

    python benchmarks/latency.py [--duration-s 600] [--repeats 3] [--window 1] [--json]

For each combination of filter mode (fixed, time-varying) and Zenoh mode (peer: the
services connect directly after the router introduces them; client: everything through
the router), runs ``odfdist launch`` on the paper scenario with two subsystems, as fast
as the filters go, and reports the median and 99th-percentile latency from the source
publishing z_k to the coordinator holding the contracted estimate x^_(k+1), with its parts
(until the last estimate left its subsystem, that estimate's trip to the coordinator's main
loop, the coordinator's own work: each part's median), messages and bytes per step and the
steps per second.  ``--window 1`` (the default here) runs lock-step
(the source sends z_(k+1) when step k is acknowledged), so the latency is one step's own;
``--window 8`` (launch's default) lets measurements run ahead, for throughput, and the
latency then includes the wait in the queue.

In the same run it measures the floor: the Zenoh round trip between two Python processes
with the services' configuration (peers through a router on loopback), four ways: *raw*,
each side blocking on the subscriber's own channel and answering at once with the bytes it
got; *checked*, the same threads and channels but every message a real frame, encoded and
tagged by its sender and its tag checked and decoded by its receiver (the cheapest receive
path that keeps today's integrity: no callback, no hand-off); *service*,
through :class:`odfdist.runtime.transport.service.Service` as every service receives (Zenoh's callback
thread decodes the frame and checks its tag, then hands it to the main loop) and sends
(encoded, tagged); and *hops*, that path taken apart with an INS subsystem step on each side:
encode, tag, put, delivery (the far callback starting, after the put), decode, wake-up (the
callback's hand-off to the main thread) and step, each hop's median.  A lock-step INS step's
latency is two one-way trips in a row (the measurement, then the estimates, which leave each
subsystem with its exchanges) and its period three (the acknowledgement back to the source),
so its latency is reported as a multiple of the raw and of the checked round trip.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys


def run_once(duration_s: float, mode: str, zenoh_mode: str, subsystems: int, window: int) -> dict:
    proc = subprocess.run([sys.executable, "-m", "odfdist", "launch", "--duration-s", str(duration_s),
                           "--mode", mode, "--zenoh-mode", zenoh_mode, "--subsystems", str(subsystems), "--json",
                           "--window", str(window)],
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"launch failed: {proc.stderr}")
    return json.loads(proc.stdout)


PING, PONG = "odf/floor/ping", "odf/floor/pong"
STOP_STEP = 10**9
HOPS = ("encode", "tag", "put", "delivery", "decode", "wake-up", "step")
FLOOR_KEY = b"f" * 32


def ins_subsystem():
    """Subsystem 1 of the paper scenario's ODF decomposition, time-varying: the filter whose step a
    lock-step INS run does, for the step hop."""
    import numpy as np

    from odfdist.filters.distributed import build_plan
    from odfdist.model.scenario import load_scenario

    scenario = load_scenario("paper")
    system = scenario.system()
    plan = build_plan(system.scaled(), scenario.decomposition_states("odf"), "time-varying", 10.0,
                      np.eye(system.n_states))
    return plan.subsystems[0], system.n_measurements


def hop_loop(session, listen: str, answer: str, sender: str, rounds: int, start: bool) -> dict:
    """One side of the hop benchmark: each message is an exchange frame of the INS size (7 floats,
    the first the sender's time.perf_counter() right after its put; CLOCK_MONOTONIC, one clock for
    every process here). Received: decoded and its tag checked in Zenoh's callback, handed to this
    thread through a SimpleQueue (the services' path); then one INS subsystem step; then the answer
    is encoded, tagged and put. Returns each hop's samples, s."""
    import queue
    import time

    import numpy as np
    import zenoh

    from odfdist.runtime.transport import wire

    sub_filter, m = ins_subsystem()
    z = np.zeros(m)
    received = [np.zeros(sub_filter.n_states)] * len(sub_filter.inbound_from)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    times = {hop: [] for hop in (*HOPS, "sent") if hop != "delivery"}

    def on_sample(sample) -> None:
        t0 = time.perf_counter()
        msg = wire.decode(sample.payload.to_bytes(), run="floor", expect=wire.Exchange, key=FLOOR_KEY)
        t1 = time.perf_counter()
        inbox.put((msg, t0, t1))

    subscriber = session.declare_subscriber(listen, on_sample)
    pub = session.declare_publisher(answer, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    payload = np.zeros(sub_filter.n_states)

    def send(step: int) -> None:
        t0 = payload[0] = time.perf_counter()   # the message carries when its sending began
        data = wire.encode(wire.Exchange(1, payload), run="floor", step=step, sender=sender)
        t1 = time.perf_counter()
        tagged = wire.seal_shared(FLOOR_KEY, sender, data)
        t2 = time.perf_counter()
        pub.put(tagged)
        t3 = time.perf_counter()
        times["encode"].append(t1 - t0)
        times["tag"].append(t2 - t1)
        times["put"].append(t3 - t2)

    if start:
        while not pub.matching_status.matching:
            time.sleep(0.05)
        time.sleep(0.5)
        send(0)
    for k in range(rounds):
        try:
            msg, t_callback, t_decoded = inbox.get(timeout=5.0)
        except queue.Empty:
            break
        t_main = time.perf_counter()
        if msg.step == STOP_STEP:
            break
        times["sent"].append(t_callback - msg.body.contribution[0])   # encode, tag, put and delivery
        times["decode"].append(t_decoded - t_callback)
        times["wake-up"].append(t_main - t_decoded)
        t0 = time.perf_counter()
        sub_filter.whole_step(z, received)
        times["step"].append(time.perf_counter() - t0)
        send(msg.step + 1)
    if start:
        data = wire.encode(wire.Exchange(1, payload), run="floor", step=STOP_STEP, sender=sender)
        pub.put(wire.seal_shared(FLOOR_KEY, sender, data))
    subscriber.undeclare()
    return times


def echo(endpoint: str, how: str) -> None:
    """The far end: answer every ping with a pong (run as a child process)."""
    import zenoh

    from odfdist.runtime.transport import wire
    from odfdist.runtime.transport.service import Received, Service
    from odfdist.runtime.transport.zconfig import session_config

    with zenoh.open(session_config("subsystem", connect=[endpoint])) as session:
        if how == "hops":
            times = hop_loop(session, PING, PONG, "subsystem-2", 10**9, start=False)
            print(json.dumps(times))
            return
        pub = session.declare_publisher(PONG)
        if how == "raw":
            sub = session.declare_subscriber(PING)
            while True:
                sample = sub.recv()
                if sample.payload.to_bytes() == b"stop":
                    return
                pub.put(sample.payload.to_bytes())
        if how == "checked":
            sub = session.declare_subscriber(PING)
            while True:
                data = sub.recv().payload.to_bytes()
                if data == b"stop":
                    return
                msg = wire.decode(data, run="floor", expect=wire.Exchange, key=FLOOR_KEY)
                pub.put(wire.encode(wire.Exchange(1, msg.body.contribution), run="floor", step=msg.step,
                                    sender="subsystem-2", key=FLOOR_KEY))
        svc = Service("subsystem-2", "floor", session, key=FLOOR_KEY)
        svc.subscribe("odf/floor/exchange/2/1", wire.Exchange)
        while True:
            item = svc.next_message(30.0)
            if not isinstance(item, Received):
                return
            body = item.message.body
            if item.message.step == STOP_STEP:
                return
            svc.send("odf/floor/exchange/1/2", wire.Exchange(1, body.contribution), item.message.step)


def round_trip_ms(samples: int = 2000) -> dict:
    """Median and p99 round trip (ms) between two Python processes, four ways: *raw* Zenoh (each
    side blocking on its subscriber's own channel, answering at once); *checked*, the same with
    every message encoded and tagged by its sender, checked and decoded by its receiver, in the
    receiving thread; *service*, through
    :class:`odfdist.runtime.transport.service.Service` as every service receives and sends; and *hops*, the
    same path taken apart (each hop's median, ms, both directions pooled; delivery is from one
    process's sending to the other's callback starting, less the encoding, the tag and the put),
    with an INS subsystem step on each side as in a lock-step run."""
    import time

    import numpy as np
    import zenoh

    from odfdist.runtime.transport import wire
    from odfdist.runtime.run.processes import free_port, wait_for_port
    from odfdist.runtime.transport.service import Received, Service
    from odfdist.runtime.transport.zconfig import session_config

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([sys.executable, "-m", "odfdist", "router", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out = {}
    try:
        wait_for_port("127.0.0.1", port, 20.0, router)
        for how in ("raw", "checked", "service", "hops"):
            far = subprocess.Popen([sys.executable, __file__, "--echo", endpoint, how], stdout=subprocess.PIPE,
                                   text=True)
            with zenoh.open(session_config("subsystem", connect=[endpoint])) as session:
                times = []
                if how in ("raw", "checked"):
                    pub, sub = session.declare_publisher(PING), session.declare_subscriber(PONG)
                    while not pub.matching_status.matching:
                        time.sleep(0.05)
                    time.sleep(0.5)
                    payload, x = bytes(120), np.zeros(7)
                    for i in range(samples + 200):
                        t0 = time.perf_counter()
                        if how == "raw":
                            pub.put(payload)
                            sub.recv()
                        else:
                            pub.put(wire.encode(wire.Exchange(2, x), run="floor", step=i, sender="subsystem-1",
                                                key=FLOOR_KEY))
                            wire.decode(sub.recv().payload.to_bytes(), run="floor", expect=wire.Exchange,
                                        key=FLOOR_KEY)
                        times.append(time.perf_counter() - t0)
                    pub.put(b"stop")
                elif how == "service":
                    svc = Service("subsystem-1", "floor", session, key=FLOOR_KEY)
                    svc.subscribe("odf/floor/exchange/1/2", wire.Exchange)
                    x = np.zeros(7)
                    for i in range(samples + 200):
                        t0 = time.perf_counter()
                        svc.send("odf/floor/exchange/2/1", wire.Exchange(2, x), i)
                        while not isinstance(item := svc.next_message(2.0), Received) or item.message.step != i:
                            if item is None:
                                svc.send("odf/floor/exchange/2/1", wire.Exchange(2, x), i)
                                t0 = time.perf_counter()
                        times.append(time.perf_counter() - t0)
                    svc.send("odf/floor/exchange/2/1", wire.Exchange(2, x), STOP_STEP)
                else:
                    near = hop_loop(session, PONG, PING, "subsystem-1", samples + 200, start=True)
                    far_times = json.loads(far.communicate(timeout=30)[0])
                    hops = {hop: 1e3 * statistics.median(near[hop][200:] + far_times[hop][200:])
                            for hop in (*HOPS, "sent") if hop != "delivery"}
                    # delivery: from the put's start to the far callback's, less the put itself
                    hops["delivery"] = hops.pop("sent") - hops["encode"] - hops["tag"] - hops["put"]
                    out["hops"] = hops
                far.wait(10)
            if times:
                kept = sorted(times[200:])   # after the connection has settled
                out[how] = {"median": 1e3 * statistics.median(kept), "p99": 1e3 * kept[int(0.99 * len(kept))]}
    finally:
        router.terminate()
        router.wait(10)
    return out


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--echo":
        echo(sys.argv[2], sys.argv[3])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=600)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--subsystems", type=int, default=2)
    ap.add_argument("--window", type=int, default=1,
                    help="measurements in flight (1: lock-step, the per-step latency; 8: launch's default, throughput)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--floor-only", action="store_true", help="measure the Zenoh round trip only")
    args = ap.parse_args()
    floors = [round_trip_ms()]
    if args.floor_only:
        if args.json:
            print(json.dumps(floors[0], indent=2))
            return
        f = floors[0]
        print(f"round trip between two Python processes, median (p99): raw Zenoh {f['raw']['median']:.3f} "
              f"({f['raw']['p99']:.3f}) ms, checked frames {f['checked']['median']:.3f} ({f['checked']['p99']:.3f}) "
              f"ms, through the services' path {f['service']['median']:.3f} ({f['service']['p99']:.3f}) ms")
        print("one way through the services' path, each hop's median (ms): "
              + ", ".join(f"{hop} {f['hops'][hop]:.4f}" for hop in HOPS))
        return
    rows = []
    for mode in ("fixed", "time-varying"):
        for zenoh_mode in ("peer", "client"):
            reports = [run_once(args.duration_s, mode, zenoh_mode, args.subsystems, args.window)
                       for _ in range(args.repeats)]
            med = [r["latency_ms"]["median"] for r in reports]
            p99 = [r["latency_ms"]["p99"] for r in reports]
            rows.append({
                "mode": mode, "zenoh_mode": zenoh_mode, "steps": reports[0]["steps"],
                "median_ms": {"min": min(med), "median": statistics.median(med), "max": max(med)},
                "p99_ms": {"min": min(p99), "median": statistics.median(p99), "max": max(p99)},
                "messages_per_step": reports[0]["messages_per_step"], "bytes_per_step": reports[0]["bytes_per_step"],
                "max_rel_diff": max(r["max_rel_diff"] for r in reports),
                "steps_per_s": statistics.median(r["steps"] / r["wall_s"] for r in reports),
                "subsystem_compute_ms": max(r["speedup"]["step"]["critical_ms"] for r in reports),
                # where the latency goes (the coordinator's split at the estimate that arrived last), median of runs
                "latency_parts_ms": {part: statistics.median(r["latency_parts_ms"][part] for r in reports)
                                     for part in reports[0]["latency_parts_ms"]},
            })
            floors.append(round_trip_ms())   # the floor again between the rows: the machine drifts
    floor = statistics.median(f["service"]["median"] for f in floors)
    raw = statistics.median(f["raw"]["median"] for f in floors)
    checked = statistics.median(f["checked"]["median"] for f in floors)
    for r in rows:
        r["median_over_round_trip"] = r["median_ms"]["median"] / raw
        r["median_over_checked_round_trip"] = r["median_ms"]["median"] / checked
    if args.json:
        print(json.dumps({"subsystems": args.subsystems, "repeats": args.repeats, "rows": rows,
                          "round_trip_ms": floors}, indent=2))
        return
    print(f"Zenoh round trip between two Python processes (median of {len(floors)} measurements, each the median "
          f"of 2,000): raw {raw:.3f} ms, checked frames {checked:.3f} ms, through the services' receive and send "
          f"path {floor:.3f} ms")
    print("one way through the services' path, each hop's median (ms, the first measurement): "
          + ", ".join(f"{hop} {floors[0]['hops'][hop]:.4f}" for hop in HOPS))
    print(f"{args.subsystems} subsystems, {rows[0]['steps']} steps, {args.repeats} runs each "
          "(latency: min / median / max over runs of each run's median)")
    print(f"{'mode':<14}{'zenoh':<8}{'median ms':>24}{'x raw':>8}{'x checked':>10}{'p99 ms (median)':>17}{'msg/step':>10}"
          f"{'B/step':>9}{'steps/s':>9}{'own step ms':>12}{'max rel diff':>14}  to last estimate / its trip / "
          "coordinator, ms")
    for r in rows:
        m = r["median_ms"]
        print(f"{r['mode']:<14}{r['zenoh_mode']:<8}{m['min']:>8.3f}{m['median']:>8.3f}{m['max']:>8.3f}"
              f"{r['median_over_round_trip']:>8.1f}{r['median_over_checked_round_trip']:>10.1f}{r['p99_ms']['median']:>17.3f}{r['messages_per_step']:>10.1f}"
              f"{r['bytes_per_step']:>9.0f}{r['steps_per_s']:>9.0f}{r['subsystem_compute_ms']:>12.4f}"
              f"{r['max_rel_diff']:>14.2e}  " + " / ".join(f"{v:.3f}" for v in r["latency_parts_ms"].values()))


if __name__ == "__main__":
    main()
