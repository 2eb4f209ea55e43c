"""Benchmark: where the time of a small ARE solve goes (the INS model and its ODF subsystems).

    python benchmarks/riccati_small.py [--calls 2000] [--json]

For the paper's INS model (10 states) and its two ODF subsystems (7 and 6 states), times in
this process, each call repeated back to back: the complete ``solve_filter_are``, and its
one part that grows with n, the Schur decomposition of the 2n x 2n Hamiltonian (LAPACK
dgees) and its ordering (dtrsen).  Prints minima and medians in microseconds and the ratio
of the full model's time to the larger subsystem's, beside the cubic-cost model.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
from scipy.linalg import lapack

from odfdist.bench.synthesis import ins_case
from odfdist.filters import riccati


def times_us(fn, calls: int) -> dict:
    fn()
    out = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e6)
    return {"min": min(out), "median": statistics.median(out)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    case = ins_case()
    dec = case.decompositions["odf"]
    models = [case.system] + [dec.subsystem_model(i) for i in range(len(dec.subsystems))]
    rows = []
    for m in models:
        _, _, As, Ws, Cs, Rs = riccati.scaled_problem(m.A, m.W, m.C, m.R, None)
        H = riccati._hamiltonian(As, Ws, Cs.T @ riccati._solve_rs(Rs, Cs))
        n2 = H.shape[0]
        lwork = max(int(lapack.dgees(riccati._no_select, H, compute_v=1, sort_t=0, lwork=-1)[5][0]), 3 * n2)
        T, _, wr, _, Z, _, _ = lapack.dgees(riccati._no_select, np.array(H, order="F"), compute_v=1, sort_t=0,
                                            lwork=lwork)
        select = (wr < 0).astype(np.int32)
        rows.append({
            "n": m.n_states,
            "solve_us": times_us(lambda: riccati.solve_filter_are(m.A, m.W, m.C, m.R, check_stability=False),
                                 args.calls),
            "dgees_us": times_us(lambda: lapack.dgees(riccati._no_select, np.array(H, order="F"), compute_v=1,
                                                      sort_t=0, lwork=lwork, overwrite_a=1), args.calls),
            "dtrsen_us": times_us(lambda: lapack.dtrsen(select, T.copy(order="F"), Z.copy(order="F"), job="N"),
                                  args.calls),
        })
    full, sub = rows[0], max(rows[1:], key=lambda r: r["n"])
    ratios = {key: full[key]["min"] / sub[key]["min"] for key in ("solve_us", "dgees_us", "dtrsen_us")}
    ratios["cubic_model"] = full["n"] ** 3 / sub["n"] ** 3
    if args.json:
        print(json.dumps({"rows": rows, "ratio_full_to_largest_subsystem_min": ratios}, indent=2))
        return
    print(f"{'n':>3} {'solve min/median us':>22} {'dgees min/median us':>22} {'dtrsen min/median us':>22}")
    for r in rows:
        print(f"{r['n']:>3} " + " ".join(f"{r[k]['min']:>10.1f} /{r[k]['median']:>9.1f}"
                                        for k in ("solve_us", "dgees_us", "dtrsen_us")))
    print(f"n = {full['n']} against n = {sub['n']} (minima): solve {ratios['solve_us']:.2f}, dgees "
          f"{ratios['dgees_us']:.2f}, dtrsen {ratios['dtrsen_us']:.2f}; cubic model {ratios['cubic_model']:.2f}")


if __name__ == "__main__":
    main()
