"""Benchmark: what a key per link costs a message, against one shared key, side by side in one run.

    python benchmarks/seal_cost.py [--rounds 20000] [--json]

For the INS run's measurement (heard by the coordinator and 2 subsystems), its exchange (one
receiver) and a chain run's measurement with K = 8 (9 receivers): the time to seal (encode and tag)
and to open (verify and decode) one message, with the run's one shared key (one tag, what every
message carried before) and with key rings (one tag per receiver), in microseconds, medians of
alternating batches.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from odfdist.runtime.transport import wire
from odfdist.runtime.transport.keys import Keys
from odfdist.runtime.transport.linkkeys import key_rings, run_links

RUN = "bench"
MASTER = bytes(range(32))
SHARED = bytes(range(32, 64))


def cases():
    keys = Keys(RUN)
    out = []
    for label, k, body, sender, key, receiver in (
            ("INS measurement (3 receivers)", 2, wire.Measurement(np.zeros(2), 1.0), "source", keys.measurement,
             "subsystem-1"),
            ("INS exchange (1 receiver)", 2, wire.Exchange(2, np.zeros(6)), "subsystem-1", keys.exchange(2, 1),
             "subsystem-2"),
            ("chain K = 8 measurement (9 receivers)", 8, wire.Measurement(np.zeros(8), 1.0), "source", keys.measurement,
             "subsystem-5")):
        rings = key_rings(MASTER, RUN, run_links(k, {i: {i - 1, i + 1} for i in range(1, k + 1)}))
        out.append((label, body, sender, key, rings[sender], rings[receiver]))
    return out


def timed(fn, rounds: int) -> float:
    t0 = time.perf_counter()
    for _ in range(rounds):
        fn()
    return (time.perf_counter() - t0) / rounds * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=20000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    keys = Keys(RUN)
    rows = []
    for label, body, sender, key, ring, receiver_ring in cases():
        receivers = keys.receivers(key)
        shared = wire.encode(body, run=RUN, step=1, sender=sender, key=SHARED)
        linked = wire.encode(body, run=RUN, step=1, sender=sender, key=ring, receivers=receivers)
        samples = {"seal_shared": [], "seal_link": [], "open_shared": [], "open_link": []}
        batch = max(1, args.rounds // 10)
        for repeat in range(10):   # alternating, so that the machine's drift falls on both alike
            order = [("shared", SHARED, None, shared, SHARED), ("link", ring, receivers, linked, receiver_ring)]
            for name, seal_key, recv, payload, open_key in (order if repeat % 2 == 0 else order[::-1]):
                samples[f"seal_{name}"].append(timed(
                    lambda: wire.encode(body, run=RUN, step=1, sender=sender, key=seal_key, receivers=recv), batch))
                samples[f"open_{name}"].append(timed(lambda: wire.decode(payload, run=RUN, key=open_key), batch))
        med = {k: statistics.median(v) for k, v in samples.items()}
        rows.append({"message": label, "bytes_shared": len(shared), "bytes_link": len(linked), **med})
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'message':<40}{'bytes':>12}{'seal us':>18}{'open us':>18}   (shared key -> key per link)")
    for r in rows:
        print(f"{r['message']:<40}{r['bytes_shared']:>5} -> {r['bytes_link']:<5}"
              f"{r['seal_shared']:>8.2f} -> {r['seal_link']:<7.2f}{r['open_shared']:>8.2f} -> {r['open_link']:<7.2f}")


if __name__ == "__main__":
    main()
