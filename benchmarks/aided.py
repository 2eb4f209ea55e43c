"""Alignment in motion aided by GNSS over seeded drives: how often the answer lies inside 3 sigma
of the truth, the heading's 1 sigma, and the wall time of a 10-minute 100 Hz drive.

    python benchmarks/aided.py [--seeds 50] [--filter kalman|odf]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from odfdist.imu.aided import AidedOptions, align_in_motion
from odfdist.imu.drive import Segment, drive_truth, profile, simulate_drive
from odfdist.imu.fine import angle_error_deg
from odfdist.imu.grade import Grade

GRADES = {"mems (30 deg/h, 0.15 deg/rt-h, 1 mg)": Grade("mems-drive", 30.0, 0.15, 1000.0, 100.0),
          "navigation": Grade("navigation", 0.0035, 0.002, 25.0, 5.0)}


def main(seeds: int, filter_name: str = "kalman") -> None:
    car = drive_truth(profile("car"), 100.0, 45.0, 10.0, 100.0, 30.0)
    for name, grade in GRADES.items():
        inside, heading_sigma = 0, []
        for seed in range(seeds):
            sim = simulate_drive(car, grade, seed)
            r = align_in_motion(sim.imu, sim.gnss, AidedOptions(grade, filter=filter_name))
            e = angle_error_deg(r.euler_deg[-1], car.euler_deg[-1])
            inside += bool(np.all(np.abs(e) <= 3.0 * r.sigma_deg[-1]))
            heading_sigma.append(r.sigma_deg[-1, 2])
        print(f"{filter_name}, {name}: {inside} of {seeds} drives inside 3 sigma (roll, pitch and heading); heading 1 sigma "
              f"{min(heading_sigma):.4f} to {max(heading_sigma):.4f} deg")
    long = drive_truth(profile("car") + (Segment(5.0, 2.0),) + profile("car")[1:], 100.0, 45.0, 10.0, 100.0, 30.0)
    grade = GRADES["mems (30 deg/h, 0.15 deg/rt-h, 1 mg)"]
    sim = simulate_drive(long, grade, 1)
    t0 = time.perf_counter()
    align_in_motion(sim.imu, sim.gnss, AidedOptions(grade, filter=filter_name))
    print(f"{filter_name}: a {long.time_s[-1] / 60:.1f}-minute drive at 100 Hz: aligned in {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--filter", choices=["kalman", "odf"], default="kalman")
    args = parser.parse_args()
    main(args.seeds, args.filter)
