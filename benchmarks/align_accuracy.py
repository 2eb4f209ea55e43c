"""Benchmark: how honest and how good each filter's alignment is, over seeded stationary logs.

    python benchmarks/align_accuracy.py [--family quiet|disturbed|mems] [--logs 50] [--duration-s 600]
                                        [--grade navigation] [--loop feed-forward|closed] [--json]

Each log: a random place (both hemispheres, |lat| 10 to 65 deg), heading (all quadrants) and
tilts of a few degrees, aligned with a 60 s coarse window and a 10 Hz filter.

* quiet: simulated at 20 Hz; per filter and angle the share of logs whose final error lies within
  3 sigma, the mean of (error / sigma)^2 (1 for an honest sigma), and the mean final sigma over
  the grade's static limit (level: accel bias / g; heading: east gyro bias / (Omega cos L)), and
  the mean (error / sigma)^2 of the gyro drift estimates (NED) against the drawn biases.
* disturbed: 100 Hz, the base swaying (roll and pitch 0.1 to 0.3 deg, heading 0.02 to 0.1 deg,
  periods 2 to 6 s), the IMU at a lever arm of up to 1.5 m per axis, band-limited vibration of
  0.13 to 0.18 m/s^2 per sample (8 to 30 Hz); the same shares, the innovations' mean NIS / 2, and
  each log's final sigma over the sigma of the same sensor and seed on a quiet base.
* mems: 100 Hz, the mems grade: levelled (roll, pitch; no heading claimed); the same shares for
  roll and pitch, and the gyro bias (body) inside 3 sigma of the one drawn.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from odfdist.errors import InputError
from odfdist.imu.align import (
    AlignmentOptions,
    angle_error_deg,
    inspect_log,
    level_alignment,
    prepare_alignment,
    run_filter,
    static_limits_deg,
    summarize,
)
from odfdist.imu.gradesource import load_grade
from odfdist.imu.log import ImuLog, Truth
from odfdist.imu.simulate import Disturbance, simulate_stationary, stationary_draws

FILTERS = ("kalman", "odf", "ordinary", "federated")
ANGLES = ("roll", "pitch", "heading")


def as_log(sim, seed: int) -> ImuLog:
    roll, pitch, heading = sim.truth_euler_deg
    return ImuLog(sim.time_s, sim.gyro, sim.accel, sim.sensor_type, f"seed {seed}", "sim", Truth(roll, pitch, heading))


def disturbance_draw(rng: np.random.Generator) -> Disturbance:
    return Disturbance((float(rng.uniform(0.1, 0.3)), float(rng.uniform(0.1, 0.3)), float(rng.uniform(0.02, 0.1))),
                       tuple(float(v) for v in rng.uniform(2, 6, 3)), tuple(float(v) for v in rng.uniform(-1.5, 1.5, 3)),
                       float(rng.uniform(0.13, 0.18)), (8.0, 30.0))


def shares(ratios: np.ndarray, names=ANGLES) -> dict:
    return {"inside_3_sigma": dict(zip(names, (np.abs(ratios) <= 3).mean(axis=0).tolist())),
            "mean_squared_error_over_sigma": dict(zip(names, (ratios ** 2).mean(axis=0).tolist()))}


def quiet_or_disturbed(args, grade, disturbed: bool) -> dict:
    filters = FILTERS
    ratios = {f: [] for f in filters}
    over = {f: [] for f in filters}
    nis = {f: [] for f in filters}
    drift = {f: [] for f in filters}
    refused: list[str] = []
    rate = 100.0 if disturbed else 20.0
    rng = np.random.default_rng(11)
    for seed, traj in stationary_draws(args.logs, 7):
        options = AlignmentOptions(traj.lat_deg, traj.lon_deg, traj.height_m, grade, 10.0, 60.0, loop=args.loop)
        disturbance = disturbance_draw(rng) if disturbed else None
        sim = simulate_stationary(traj, grade, args.duration_s, rate, seed, disturbance=disturbance)
        try:
            prep = prepare_alignment(as_log(sim, seed), options)
        except InputError as exc:   # refused (a coarse heading beyond the small-angle model): counted, said why
            refused.append(f"lat {traj.lat_deg:.1f}: {exc}")
            continue
        if disturbed:   # the same sensor and seed on a quiet base: the sigma to compare with
            quiet = prepare_alignment(as_log(simulate_stationary(traj, grade, args.duration_s, rate, seed), seed), options)
        limits = static_limits_deg(prep)
        limit = np.array([limits["level"], limits["level"], limits["heading"]])
        for name in filters:
            run = run_filter(prep, name, "time-varying")
            r = summarize(prep, run, 10**9)
            err = angle_error_deg(r.attitude.euler_deg, sim.truth_euler_deg)
            ratios[name].append(err / r.attitude.sigma_deg)
            nis[name].append(run.nis.mean() / 2)
            true_drift = traj.attitude.apply(sim.gyro_bias_rad_s) / (np.pi / 180 / 3600)
            drift[name].append((r.gyro_drift_ned_deg_h - true_drift) / r.gyro_drift_sigma_deg_h)
            if disturbed:
                q = summarize(quiet, run_filter(quiet, name, "time-varying"), 10**9).attitude.sigma_deg
                over[name].append(r.attitude.sigma_deg / q)
            else:
                over[name].append(r.attitude.sigma_deg / limit)
    out = {"refused": refused} if refused else {}
    key = "sigma_over_quiet" if disturbed else "sigma_over_limit"
    for name in filters:
        out[name] = {**shares(np.array(ratios[name])),
                     key: dict(zip(ANGLES, np.array(over[name]).mean(axis=0).tolist())),
                     "mean_nis_over_expected": float(np.mean(nis[name])),
                     "gyro_drift_mean_squared_error_over_sigma": dict(zip("NED", (np.array(drift[name]) ** 2)
                                                                          .mean(axis=0).tolist()))}
        if disturbed:
            out[name]["sigma_over_quiet_max"] = dict(zip(ANGLES, np.array(over[name]).max(axis=0).tolist()))
    return out


def mems(args, grade) -> dict:
    ratios, bias_inside = [], []
    for seed, traj in stationary_draws(args.logs, 7):
        options = AlignmentOptions(traj.lat_deg, traj.lon_deg, traj.height_m, grade, 10.0, 60.0)
        sim = simulate_stationary(traj, grade, args.duration_s, 100.0, seed)
        log = as_log(sim, seed)
        inspection = inspect_log(log, options)
        if not inspection.level_only:
            raise SystemExit(f"seed {seed}: a {grade.name} log was taken as gyrocompassing")
        level = level_alignment(log, options, inspection)
        ratios.append(angle_error_deg(level.euler_deg[:2], sim.truth_euler_deg[:2]) / level.sigma_deg[:2])
        bias = sim.gyro_bias_rad_s / (np.pi / 180 / 3600)
        bias_inside.append(np.abs(level.gyro_bias_body_deg_h - bias) <= 3 * level.gyro_bias_sigma_deg_h)
    return {"level": {**shares(np.array(ratios), ANGLES[:2]), "heading": "not claimed",
                      "gyro_bias_inside_3_sigma": dict(zip("xyz", np.mean(bias_inside, axis=0).tolist()))}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", choices=["quiet", "disturbed", "mems"], default="quiet")
    ap.add_argument("--logs", type=int, default=50)
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--grade", default=None, help="default: navigation (mems for --family mems)")
    ap.add_argument("--loop", choices=["feed-forward", "closed"], default="feed-forward")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    grade = load_grade(args.grade or ("mems" if args.family == "mems" else "navigation"))
    t0 = time.perf_counter()
    filters = mems(args, grade) if args.family == "mems" else quiet_or_disturbed(args, grade, args.family == "disturbed")
    out = {"family": args.family, "loop": args.loop, "logs": args.logs, "duration_s": args.duration_s, "grade": grade.name,
           "wall_s": time.perf_counter() - t0, "filters": filters}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{args.logs} {args.family} logs of {args.duration_s:g} s, {grade.name} grade ({out['wall_s']:.0f} s)")
    for reason in filters.pop("refused", []):
        print(f"refused: {reason}")
    for name, f in filters.items():
        cells = [f"{k}: " + "/".join(f"{v:.2f}" for v in f[k].values()) for k, v in f.items() if isinstance(v, dict)]
        extra = [f"{k}: {v:.2f}" for k, v in f.items() if isinstance(v, float)]
        print(f"{name:<11}" + "; ".join(cells + extra))


if __name__ == "__main__":
    main()
