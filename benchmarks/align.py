"""Benchmark: aligning a 10-minute 100 Hz stationary log, odfdist against python-ins, side by side.

    python benchmarks/align.py [--duration-s 600] [--rate-hz 100] [--grade navigation] [--json]

Writes a navigation-grade log with ``odfdist imu-sim`` (CSV, truth beside it), then in one run:

* ``odfdist align LOG`` as a user runs it (a new process: start-up, reading the CSV, coarse
  alignment, mechanization, the ODF and the Kalman filter), wall time;
* python-ins' ``filters.run_feedback_filter`` (an error-state EKF with feedback) on the same
  samples: increments from ``strapdown.compute_increments_from_imu``, started from odfdist's
  coarse attitude with its expected 1 sigma, the known position and zero NED velocity as
  measurements at 10 Hz with the same 1 mm/s sigma, the grade's bias and noise figures as its
  sensor models; wall time in this process, numba compilation included as a user meets it.

Prints both times, both final attitudes with their 1 sigma, and both errors against the truth.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def run_odfdist(log: Path) -> tuple[float, dict]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "odfdist", "align", str(log), "--json"], capture_output=True,
                          text=True, timeout=600)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"odfdist align failed: {proc.stderr}")
    return wall, json.loads(proc.stdout)


def run_pyins(log_path: Path, report: dict, grade) -> tuple[float, dict]:
    import pandas as pd
    from pyins import filters, inertial_sensor, measurements, strapdown

    from odfdist.imu.log import read_log

    t0 = time.perf_counter()
    log = read_log(log_path)
    imu = pd.DataFrame(np.column_stack([log.gyro, log.accel]), index=log.time_s,
                       columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"])
    increments = strapdown.compute_increments_from_imu(imu, log.sensor_type)
    place, coarse = report["place"], report["coarse"]
    start = float(log.time_s[0] + coarse["window_s"])
    increments = increments[increments.index > start]
    pva = pd.Series({"lat": place["lat_deg"], "lon": place["lon_deg"], "alt": place["height_m"],
                     "VN": 0.0, "VE": 0.0, "VD": 0.0, "roll": coarse["roll_deg"], "pitch": coarse["pitch_deg"],
                     "heading": coarse["heading_deg"]}, name=start)
    times = np.arange(start, log.time_s[-1], 0.1)
    position = pd.DataFrame({"lat": place["lat_deg"], "lon": place["lon_deg"], "alt": place["height_m"]},
                            index=times)
    velocity = pd.DataFrame({"VN": 0.0, "VE": 0.0, "VD": 0.0}, index=times)
    gyro_model = inertial_sensor.EstimationModel(bias_sd=np.full(3, grade.gyro_bias_rad_s),
                                                 noise=np.full(3, grade.arw_rad_rt_s))
    accel_model = inertial_sensor.EstimationModel(bias_sd=np.full(3, grade.accel_bias_m_s2),
                                                  noise=np.full(3, grade.vrw_m_s_rt_s))
    s = coarse["sigma_deg"]
    result = filters.run_feedback_filter(
        pva, position_sd=0.01, velocity_sd=1e-3, level_sd=max(s["roll"], s["pitch"]), azimuth_sd=s["heading"],
        increments=increments, gyro_model=gyro_model, accel_model=accel_model,
        measurements=[measurements.Position(position, 0.01), measurements.NedVelocity(velocity, 1e-3)],
        time_step=0.1)
    wall = time.perf_counter() - t0
    final, sd = result.trajectory.iloc[-1], result.trajectory_sd.iloc[-1]
    return wall, {"roll_deg": float(final["roll"]), "pitch_deg": float(final["pitch"]),
                  "heading_deg": float(final["heading"]) % 360,
                  "sigma_deg": {"roll": float(sd["roll"]), "pitch": float(sd["pitch"]), "heading": float(sd["heading"])}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--rate-hz", type=float, default=100.0)
    ap.add_argument("--grade", default="navigation")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from odfdist.imu.gradesource import load_grade

    grade = load_grade(args.grade)
    with tempfile.TemporaryDirectory(prefix="odfdist-bench-align-") as tmp:
        log = Path(tmp) / "stationary.csv"
        subprocess.run([sys.executable, "-m", "odfdist", "imu-sim", str(log), "--duration-s", str(args.duration_s),
                        "--rate-hz", str(args.rate_hz), "--grade", args.grade, "--seed", str(args.seed)], check=True,
                       capture_output=True)
        truth = json.loads(Path(str(log) + ".truth.json").read_text())
        odf_wall, report = run_odfdist(log)
        pyins_wall, pyins = run_pyins(log, report, grade)
    rows = {"odfdist align (ODF)": report, "odfdist align (Kalman)": report["kalman"], "python-ins feedback EKF": pyins}
    out = {"duration_s": args.duration_s, "rate_hz": args.rate_hz, "grade": grade.name,
           "odfdist_wall_s": odf_wall, "pyins_wall_s": pyins_wall, "speed_ratio": pyins_wall / odf_wall,
           "results": {}}
    for name, r in rows.items():
        err = {a: (r[f"{a}_deg"] - truth[f"{a}_deg"] + 180) % 360 - 180 for a in ("roll", "pitch", "heading")}
        out["results"][name] = {**{k: r[k] for k in ("roll_deg", "pitch_deg", "heading_deg", "sigma_deg")},
                                "error_deg": err}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{args.duration_s:g} s at {args.rate_hz:g} Hz, {grade.name} grade: odfdist align {odf_wall:.2f} s "
          f"(whole command), python-ins run_feedback_filter {pyins_wall:.1f} s: {out['speed_ratio']:.0f}x")
    print(f"{'':<26}{'roll':>22}{'pitch':>22}{'heading':>24}   (deg: value +- 1 sigma, error)")
    for name, r in out["results"].items():
        cells = "".join(f"{r[f'{a}_deg']:>10.4f} +-{r['sigma_deg'][a]:.4f} {r['error_deg'][a]:+.4f}"
                        for a in ("roll", "pitch", "heading"))
        print(f"{name:<26}{cells}")


if __name__ == "__main__":
    main()
