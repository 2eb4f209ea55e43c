"""Benchmark: the ODF's gain designs (paper, structured, weighted) side by side.

    python benchmarks/designs.py [--sizes 20,40,80,160,320] [--subsystems 4] [--json]

1. The paper scenario: each design's steady-state 1 sigma over the optimal filter's, state by
   state (actual error covariance, a Lyapunov equation), the slowest closed-loop mode, and what
   its synthesis costs (``odfdist gains`` prints the same).
2. The time-varying counterpart, 900 s at 10 Hz from the scenario's initial covariance: the
   time-varying ODF (the paper's mean overlap) and the same with information-weighted overlap
   (filters.structured.time_varying_weighted_odf), each one's exact final 1 sigma over the
   Kalman filter's, and the cost per step of the weights against the subsystems' covariance step.
3. The oscillator chain against n (K subsystems, one block of overlap): each design's trace of
   the actual error covariance over the optimal one's and its worst state, with the structured
   design's iterations and time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from odfdist.decomposition.overlapping import decompose
from odfdist.filters.discrete import kalman_filter, subsystem_kalmans, time_varying_odf
from odfdist.filters.gains import design_filters
from odfdist.filters.structured import (
    information_weights,
    odf_designs,
    time_varying_weighted_odf,
)
from odfdist.model.general import load_system
from odfdist.model.scenario import load_scenario
from odfdist.model.setup import prepare


def steady(problem) -> dict:
    system = problem.system()
    optimal = design_filters(system, {})["full"]
    designs = odf_designs(system, problem.decomposition_states("odf"))
    out = {}
    for name, d in designs.items():
        ratio = d.filter.rms / optimal.rms
        out[name] = {"ratio": dict(zip(system.state_names, map(float, ratio))), "worst": float(ratio.max()),
                     "trace_ratio": float(np.trace(d.filter.error.P / np.outer(system.state_scale, system.state_scale))
                                          / np.trace(optimal.error.P / np.outer(system.state_scale, system.state_scale)))
                     if d.filter.error is not None else float("inf"),
                     "slowest_1_s": d.filter.closed_loop_max_real, "synthesis_s": d.synthesis["time_s"],
                     "iterations": d.structured.iterations if d.structured else None}
    out["optimal_slowest_1_s"] = optimal.closed_loop_max_real
    return out


def time_varying(duration_s: float = 900.0, rate_hz: float = 10.0) -> dict:
    sc = load_scenario("paper")
    setup = prepare(sc, duration_s, rate_hz)
    dec = decompose(setup.scaled, sc.decomposition_states("odf"))
    kf = kalman_filter(setup.model, setup.P0, setup.steps)
    final = lambda f: np.sqrt(np.diag(f.predicted_cov[-1]))   # noqa: E731
    best = final(kf)
    rows = {}
    for name, f in (("paper", time_varying_odf(dec, setup.model, setup.P0, setup.steps)),
                    ("weighted", time_varying_weighted_odf(dec, setup.model, setup.P0, setup.steps))):
        ratio = final(f) / best
        rows[name] = {"ratio": dict(zip(setup.system.state_names, map(float, ratio))), "worst": float(ratio.max())}
    subs = subsystem_kalmans(dec, 1.0 / rate_hz, setup.P0)

    def each(fn, repeats=2000):
        t = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
        return 1e6 * statistics.median(t)

    riccati = max(each(lambda s=s: s.advance(s.gain())) for s in subs)
    weights = each(lambda: information_weights(dec, [s.P for s in subs]))
    rows["cost_us"] = {"slowest_subsystem_covariance_step": riccati, "weights_all_subsystems": weights}
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="20,40,80,160,320")
    ap.add_argument("--subsystems", type=int, default=4)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    paper = steady(load_scenario("paper"))
    tv = time_varying()
    chain = {}
    for n in (int(v) for v in args.sizes.split(",")):
        chain[n] = steady(load_system(f"chain:n={n},k={args.subsystems}"))
    if args.json:
        print(json.dumps({"paper": paper, "time_varying": tv, "chain": chain}, indent=2, default=float))
        return
    names = ("paper", "weighted", "structured")
    states = list(paper["paper"]["ratio"])
    print("paper scenario, steady state: 1 sigma / optimal")
    print(f"{'state':<8}" + "".join(f"{n:>12}" for n in names))
    for s in states:
        print(f"{s:<8}" + "".join(f"{paper[n]['ratio'][s]:>12.4f}" for n in names))
    print(f"{'slowest':<8}" + "".join(f"{paper[n]['slowest_1_s']:>12.3g}" for n in names)
          + f"  (optimal {paper['optimal_slowest_1_s']:.3g} 1/s)")
    print(f"{'synth ms':<8}" + "".join(f"{1e3 * paper[n]['synthesis_s']:>12.2f}" for n in names))
    print("\ntime-varying, 900 s: final 1 sigma / Kalman filter's")
    print(f"{'state':<8}{'paper':>12}{'weighted':>12}")
    for s in states:
        print(f"{s:<8}{tv['paper']['ratio'][s]:>12.4f}{tv['weighted']['ratio'][s]:>12.4f}")
    c = tv["cost_us"]
    print(f"cost per step: the weights {c['weights_all_subsystems']:.1f} us (all subsystems), the slowest "
          f"subsystem's covariance step {c['slowest_subsystem_covariance_step']:.1f} us")
    print(f"\noscillator chain, K = {args.subsystems}: trace ratio / worst state ratio to optimal")
    print(f"{'n':>5}" + "".join(f"{n:>22}" for n in names) + f"{'iterations':>12}{'structured s':>14}")
    for n, r in chain.items():
        print(f"{n:>5}" + "".join(f"{r[d]['trace_ratio']:>12.5f}{r[d]['worst']:>10.4f}" for d in names)
              + f"{r['structured']['iterations']:>12}{r['structured']['synthesis_s']:>14.3f}")


if __name__ == "__main__":
    main()
