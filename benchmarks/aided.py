"""Alignment in motion over seeded families of drives, with the faults real receivers and users
make: how often it answers, refuses or warns, whether any answer is confidently wrong, how often
the final angles lie inside 3 sigma of the truth, and the NEES over time; and the speed of a
10-minute 100 Hz drive.

    python benchmarks/aided.py [--seeds 50] [--profiles car,...] [--grades mems,...] [--jobs 2] [--json FILE]

Each family is a profile (straight, car, figure-eight, stop-and-go) and a grade (navigation,
tactical, mems, consumer); drive ``seed`` of a family starts at a latitude and heading drawn from
the seed and carries one condition, in turn: clean; GNSS tags late by 0.1 to 1 s, undeclared;
the GNSS clock 5 s or 18 s ahead; GNSS velocity noise 4 times the sigma its log states; the
antenna 1.5 m from the IMU where the lever arm is given as zero; the antenna 1.6 m from the IMU
and no lever arm given (the default: zero, to a metre).  Every drive is aligned as
``align --gnss`` aligns it (the Kalman filter, the ODF beside it).  An answer is *flagged* when the
run says it cannot be trusted (the consistency, the two filters disagreeing, heading hypotheses
still alive); *confidently wrong* when it is neither flagged nor within 4 sigma of the truth on
every angle.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from multiprocessing import Pool

import numpy as np

from odfdist.errors import InputError
from odfdist.imu.drive import Receiver, Segment, drive_truth, profile, simulate_drive
from odfdist.imu.grade import PRESETS, Grade
from odfdist.imu.motion.attitude import wrap_deg
from odfdist.imu.motion.driver import align_beside, align_in_motion
from odfdist.imu.motion.options import AidedOptions
from odfdist.imu.motion.report import beside_fields, disagreement

CONDITIONS = ("clean", "latency", "offset 5 s", "offset 18 s", "velocity noise 4x", "wrong lever arm",
              "lever arm not given")
FLAGGING = {"consistency", "filters disagree", "heading"}
TIMES = np.linspace(0.1, 1.0, 10)     # the NEES's times, as fractions of the fine filter's span


def drive_of(profile_name: str, grade: Grade, seed: int):
    """(truth, SimulatedDrive, the GNSS as the user hands it over, AidedOptions, condition)."""
    rng = np.random.default_rng(seed)
    truth = drive_truth(profile(profile_name), 100.0, float(rng.uniform(-60.0, 60.0)), float(rng.uniform(-180, 180)),
                        float(rng.uniform(0.0, 500.0)), float(rng.uniform(0.0, 360.0)))
    condition = CONDITIONS[seed % len(CONDITIONS)]
    receiver = {"latency": Receiver(latency_s=float(rng.uniform(0.1, 1.0))),
                "offset 5 s": Receiver(clock_offset_s=5.0), "offset 18 s": Receiver(clock_offset_s=18.0),
                "wrong lever arm": Receiver(lever_arm_m=(1.5, 0.0, -1.0)),
                "lever arm not given": Receiver(lever_arm_m=(1.2, 0.3, -1.0))}.get(condition, Receiver())
    sigma_vel = 0.2 if condition == "velocity noise 4x" else 0.05
    sim = simulate_drive(truth, grade, seed, sigma_vel_m_s=sigma_vel, receiver=receiver)
    gnss = dataclasses.replace(sim.gnss, sigma_vel_m_s=np.full(sim.gnss.fixes, 0.05))   # the log states 0.05
    lever = (0.0, 0.0, 0.0) if condition == "wrong lever arm" else None
    return truth, sim, gnss, AidedOptions(grade, lever_arm_m=lever), condition


def run(args) -> dict:
    profile_name, grade_name, seed = args
    grade = PRESETS[grade_name]
    truth, sim, gnss, options, condition = drive_of(profile_name, grade, seed)
    out = {"profile": profile_name, "grade": grade_name, "seed": seed, "condition": condition}
    t0 = time.perf_counter()
    try:
        result, odf = align_beside(sim.imu, gnss, options, "odf", parallel=False)   # the pool keeps the cores busy
    except InputError as exc:
        out.update(outcome="refused", line=str(exc))
        return out
    out["wall_s"] = time.perf_counter() - t0
    warnings = list(result.warnings)
    from odfdist.imu.motion.report import aided_fields

    split = disagreement(beside_fields(odf, dataclasses.replace(options, filter="odf")),
                         aided_fields(result, options), "ODF")
    if split is not None:
        warnings.append(split)
    k = np.searchsorted(truth.time_s, result.time_s)
    k = np.minimum(k, len(truth.time_s) - 1)
    error = result.euler_deg - truth.euler_deg[k]
    error[:, 2] = wrap_deg(error[:, 2])
    z = error / result.sigma_deg
    span = result.time_s[-1] - result.time_s[0]
    at = np.searchsorted(result.time_s, result.time_s[0] + TIMES * span).clip(0, len(z) - 1)
    k_odf = np.minimum(np.searchsorted(truth.time_s, odf.time_s[-1:]), len(truth.time_s) - 1)
    odf_error = odf.euler_deg[-1] - truth.euler_deg[k_odf[0]]
    odf_error[2] = wrap_deg(odf_error[2])
    out.update(odf_z=(odf_error / odf.sigma_deg[-1]).tolist(), odf_sigma_deg=odf.sigma_deg[-1].tolist())
    flagged = bool({w.quantity for w in warnings} & FLAGGING)
    out.update(outcome="flagged" if flagged else "answered", z=z[-1].tolist(), nees=np.sum(z[at] ** 2, axis=1).tolist(),
               sigma_deg=result.sigma_deg[-1].tolist(), warnings=[w.quantity for w in warnings],
               confidently_wrong=bool(not flagged and np.any(np.abs(z[-1]) > 4.0)))
    return out


def summary(rows: list[dict]) -> dict:
    answered = [r for r in rows if r["outcome"] != "refused"]
    z = np.array([r["z"] for r in answered]) if answered else np.zeros((0, 3))
    nees = np.array([r["nees"] for r in answered]) if answered else np.zeros((0, len(TIMES)))
    return {"drives": len(rows), "refused": sum(r["outcome"] == "refused" for r in rows),
            "flagged": sum(r["outcome"] == "flagged" for r in rows),
            "confidently_wrong": sum(r.get("confidently_wrong", False) for r in rows),
            "inside_3_sigma": (np.mean(np.abs(z) <= 3.0, axis=0).tolist() if len(z) else None),
            "angles_inside_3_sigma": float(np.mean(np.abs(z) <= 3.0)) if len(z) else None,
            "mean_nees_over_time": nees.mean(axis=0).tolist() if len(nees) else None,
            "heading_sigma_deg_median": float(np.median([r["sigma_deg"][2] for r in answered])) if answered else None,
            "odf_angles_inside_3_sigma": float(np.mean(np.abs([r["odf_z"] for r in answered]) <= 3.0)) if answered else None,
            "odf_heading_sigma_ratio_median": float(np.median([r["odf_sigma_deg"][2] / r["sigma_deg"][2] for r in answered]))
            if answered else None,
            "wall_s_median": float(np.median([r["wall_s"] for r in answered])) if answered else None}


def speed() -> str:
    """The 10-minute MEMS (30 deg/h) car drive's alignment time, as align --gnss runs it, and with the
    Kalman filter alone."""
    long = drive_truth(profile("car") + (Segment(5.0, 2.0),) + profile("car")[1:], 100.0, 45.0, 10.0, 100.0, 30.0)
    grade = Grade("mems-drive", 30.0, 0.15, 1000.0, 100.0)
    sim = simulate_drive(long, grade, 1)
    t0 = time.perf_counter()
    align_beside(sim.imu, sim.gnss, AidedOptions(grade), "odf")
    both = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = align_in_motion(sim.imu, sim.gnss, AidedOptions(grade))
    alone = time.perf_counter() - t0
    return (f"a {long.time_s[-1] / 60:.1f}-minute MEMS (30 deg/h) car drive at 100 Hz: {alone:.2f} s (the Kalman "
            f"filter, two passes), {both:.2f} s (and the ODF beside it, as align --gnss); heading 1 sigma "
            f"{result.sigma_deg[-1, 2]:.3f} deg")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--profiles", default="straight,car,figure-eight,stop-and-go")
    parser.add_argument("--grades", default="navigation,tactical,mems,consumer")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", default=None, help="write every drive's row here")
    parser.add_argument("--speed-only", action="store_true")
    args = parser.parse_args()
    print(speed(), flush=True)
    if args.speed_only:
        return
    families = [(p, g) for p in args.profiles.split(",") for g in args.grades.split(",")]
    work = [(p, g, s) for p, g in families for s in range(args.seeds)]
    with Pool(args.jobs) as pool:
        rows = pool.map(run, work, chunksize=1)
    print(f"{'family':28s} {'drives':>6s} {'refused':>7s} {'flagged':>7s} {'conf. wrong':>11s} "
          f"{'inside 3 sigma (r, p, h)':>26s} {'heading sigma':>13s} {'ODF inside':>10s} {'ODF/KF sigma':>12s}")
    table = {}
    for p, g in families:
        s = summary([r for r in rows if r["profile"] == p and r["grade"] == g])
        table[f"{p} {g}"] = s
        inside = ", ".join(f"{v:.2f}" for v in s["inside_3_sigma"]) if s["inside_3_sigma"] else "-"
        sigma = f"{s['heading_sigma_deg_median']:.3g}" if s["heading_sigma_deg_median"] is not None else "-"
        odf_in = f"{s['odf_angles_inside_3_sigma']:.2f}" if s["odf_angles_inside_3_sigma"] is not None else "-"
        ratio = f"{s['odf_heading_sigma_ratio_median']:.2f}" if s["odf_heading_sigma_ratio_median"] is not None else "-"
        print(f"{p + ' ' + g:28s} {s['drives']:6d} {s['refused']:7d} {s['flagged']:7d} {s['confidently_wrong']:11d} "
              f"{inside:>26s} {sigma:>13s} {odf_in:>10s} {ratio:>12s}", flush=True)
    for condition in CONDITIONS:
        s = summary([r for r in rows if r["condition"] == condition])
        print(f"condition {condition:20s}: {s['drives']} drives, {s['refused']} refused, {s['flagged']} flagged, "
              f"{s['confidently_wrong']} confidently wrong, angles inside 3 sigma {s['angles_inside_3_sigma']}")
    everything = summary(rows)
    print("all: " + json.dumps({k: everything[k] for k in ("drives", "refused", "flagged", "confidently_wrong",
                                                            "angles_inside_3_sigma")}))
    print("mean NEES (3 angles) at 10 %, 20 %, ... 100 % of the fine filter's span: "
          + ", ".join(f"{v:.2f}" for v in everything["mean_nees_over_time"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "families": table}, f, indent=1)


if __name__ == "__main__":
    main()
