"""Alignment in motion on a real drive: a minute on a freeway of comma.ai's comma2k19 dataset
(tests/data/comma2k19-freeway-minute: a phone's IMU at 104.26 Hz on its recorded stamps, a u-blox
receiver at 10 Hz, and comma's post-processed pose as the reference; its README says how far the
reference can be trusted: heading about 3 deg, roll and pitch about 0.5 deg)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "data" / "comma2k19-freeway-minute"
REFERENCE_SIGMA_DEG = {"roll": 0.5, "pitch": 0.5, "heading": 3.0}


def reference_at(t_s: float) -> dict:
    ref = np.loadtxt(DATA / "reference.csv", delimiter=",", skiprows=1)
    row = ref[np.argmin(np.abs(ref[:, 0] - t_s))]
    return dict(zip(("roll", "pitch", "heading"), row[1:]))


def align(imu: str, *extra) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "odfdist", "align", str(DATA / imu), "--gnss", str(DATA / "gnss.csv"),
                           "--grade", "consumer", "--json", *extra], capture_output=True, text=True)


def combined_errors(payload: dict) -> dict:
    """Each angle's error against the reference over sqrt(sigma^2 + the reference's sigma^2)."""
    ref = reference_at(payload["imu"]["span_s"][1])
    out = {}
    for name in ("roll", "pitch", "heading"):
        error = (payload[f"{name}_deg"] - ref[name] + 180.0) % 360.0 - 180.0
        out[name] = error / np.hypot(payload["sigma_deg"][name], REFERENCE_SIGMA_DEG[name])
    return out


def test_the_freeway_minute_aligns_within_three_combined_sigma_of_the_reference_with_no_false_claim():
    """align imu.csv --gnss gnss.csv --grade consumer, nothing else: the phone's 104.26 Hz stamps taken
    as they are (no --rate-hz), the answer within 3 combined sigma of the reference on roll, pitch and
    heading, and heading not claimed known to 1 deg (a consumer IMU on a drive without a turn)."""
    out = align("imu.csv")
    assert out.returncode == 0, out.stderr
    payload = json.loads(out.stdout)
    z = combined_errors(payload)
    assert all(abs(v) <= 3.0 for v in z.values()), z
    assert payload["heading_known_1deg_s"] is None
    assert payload["imu"]["rate_hz"] == pytest.approx(104.26, abs=0.05)
    assert "Traceback" not in out.stderr


def test_the_raw_gyro_is_named_beyond_the_grade_and_still_answered_right():
    """The same minute with Android's raw gyro (its 3.9 deg/s bias on z left in: beyond a consumer
    grade's 1 deg/s, though inside the 4 sigma a refusal needs): the bias is named, and the answer
    is still right (3 combined sigma): the filter estimates the bias from the drive."""
    out = align("imu-gyro-uncalibrated.csv")
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    payload = json.loads(out.stdout)
    assert any(w["quantity"] == "gyro bias" for w in payload["warnings"])
    assert all(abs(v) <= 3.0 for v in combined_errors(payload).values())
