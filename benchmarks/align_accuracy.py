"""Benchmark: how honest and how good each filter's alignment is, over seeded stationary logs.

    python benchmarks/align_accuracy.py [--logs 50] [--duration-s 600] [--grade navigation] [--json]

Each log: a random place (both hemispheres, |lat| 10 to 65 deg), heading (all quadrants) and
tilts of a few degrees, simulated at 20 Hz, aligned with a 60 s coarse window and a 10 Hz
filter.  Per filter and angle: the share of logs whose final error lies within 3 sigma, the
mean of (error / sigma)^2 (1 for an honest sigma), and the mean final sigma over the grade's
static limit (level: accel bias / g; heading: east gyro bias / (Omega cos L)).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from odfdist.imu.align import (
    AlignmentOptions,
    angle_error_deg,
    prepare_alignment,
    run_filter,
    static_limits_deg,
    summarize,
)
from odfdist.imu.grade import load_grade
from odfdist.imu.log import ImuLog, Truth
from odfdist.imu.simulate import simulate_stationary, stationary_draws

FILTERS = ("kalman", "odf", "ordinary", "federated")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=50)
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--grade", default="navigation")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    grade = load_grade(args.grade)
    ratios = {f: [] for f in FILTERS}
    over_limit = {f: [] for f in FILTERS}
    t0 = time.perf_counter()
    for seed, traj in stationary_draws(args.logs, 7):
        lat = traj.lat_deg
        sim = simulate_stationary(traj, grade, args.duration_s, 20.0, seed)
        log = ImuLog(sim.time_s, sim.gyro, sim.accel, "rate", f"seed {seed}", "sim",
                     Truth(traj.roll_deg, traj.pitch_deg, traj.heading_deg % 360))
        prep = prepare_alignment(log, AlignmentOptions(lat, traj.lon_deg, traj.height_m, grade, 10.0, 60.0))
        limits = static_limits_deg(prep)
        limit = np.array([limits["level"], limits["level"], limits["heading"]])
        for name in FILTERS:
            r = summarize(prep, run_filter(prep, name, "time-varying"), 10**9)
            err = angle_error_deg(r.attitude.euler_deg, [traj.roll_deg, traj.pitch_deg, traj.heading_deg % 360])
            ratios[name].append(err / r.attitude.sigma_deg)
            over_limit[name].append(r.attitude.sigma_deg / limit)
    out = {"logs": args.logs, "duration_s": args.duration_s, "grade": grade.name, "wall_s": time.perf_counter() - t0,
           "filters": {}}
    for name in FILTERS:
        r, s = np.array(ratios[name]), np.array(over_limit[name])
        out["filters"][name] = {
            "inside_3_sigma": dict(zip(("roll", "pitch", "heading"), (np.abs(r) <= 3).mean(axis=0).tolist())),
            "mean_squared_error_over_sigma": dict(zip(("roll", "pitch", "heading"), (r ** 2).mean(axis=0).tolist())),
            "sigma_over_limit": dict(zip(("roll", "pitch", "heading"), s.mean(axis=0).tolist()))}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{args.logs} logs of {args.duration_s:g} s, {grade.name} grade ({out['wall_s']:.0f} s)")
    print(f"{'filter':<11}{'inside 3 sigma r/p/h':>24}{'(err/sigma)^2 r/p/h':>24}{'sigma/limit r/p/h':>24}")
    for name, f in out["filters"].items():
        cells = ["/".join(f"{v:.2f}" for v in f[k].values())
                 for k in ("inside_3_sigma", "mean_squared_error_over_sigma", "sigma_over_limit")]
        print(f"{name:<11}" + "".join(f"{c:>24}" for c in cells))


if __name__ == "__main__":
    main()
