"""A GNSS log read and checked: WGS-84's radii against pyins', a drive read back as written, and
each fault of a receiver's log refused in one line naming the row, its time or the value."""

import numpy as np
import pyins.earth
import pytest

from odfdist.errors import InputError
from odfdist.imu.gnss import DEFAULT_SIGMA_POS_M, outages, principal_radii_m, read_gnss_csv

HEADER = "time (s),lat (deg),lon (deg),height (m),vel_n (m/s),vel_e (m/s),vel_d (m/s)"


def drive(seconds=60.0, rate_hz=5.0, v_ned=(8.0, 6.0, 0.0), lat0=45.0, lon0=10.0, h0=100.0):
    """Fixes of a vehicle at the NED velocity ``v_ned`` (constant, or a function of t in s), its
    position integrated with pyins' radii (an independent Earth model) in steps of 10 ms."""
    velocity = v_ned if callable(v_ned) else (lambda t: np.asarray(v_ned, dtype=float))
    t = np.arange(0.0, seconds + 1e-9, 1.0 / rate_hz)
    lat, lon, h = lat0, lon0, h0
    rows, step = [], 1e-2
    for k, tk in enumerate(t):
        if k:
            for q in range(int(round((tk - t[k - 1]) / step))):
                v = velocity(t[k - 1] + (q + 0.5) * step)   # the midpoint rule: exact to step^2
                rm, rn, rp = pyins.earth.principal_radii(lat, h)
                lat += np.degrees(v[0] * step / rm)
                lon += np.degrees(v[1] * step / rp)
                h -= v[2] * step
        rows.append([tk, lat, lon, h, *velocity(tk)])
    return np.array(rows)


def write(path, rows, header=HEADER, blank=None):
    lines = [header] + [",".join(f"{v:.10f}" for v in r) for r in rows]
    if blank is not None:   # (row, column) left empty: no fix there
        r, c = blank
        fields = lines[r + 1].split(",")
        fields[c] = ""
        lines[r + 1] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_radii_of_curvature_are_pyins_ones():
    for lat, h in ((0.0, 0.0), (45.0, 100.0), (-60.0, 2000.0), (80.0, 0.0)):
        rm, rn, _ = pyins.earth.principal_radii(lat, h)
        m_h, n_h = principal_radii_m(np.array([lat]), np.array([h]))
        assert m_h[0] == pytest.approx(rm, rel=1e-12) and n_h[0] == pytest.approx(rn, rel=1e-12)


def test_a_drive_is_read_back_as_written_with_the_default_sigmas(tmp_path):
    rows = drive()
    log = read_gnss_csv(write(tmp_path / "gnss.csv", rows))
    assert log.fixes == len(rows) and log.sigma_source == "defaults"
    np.testing.assert_array_equal(log.vel_ned_m_s, rows[:, 4:7])
    assert np.all(log.sigma_pos_m == DEFAULT_SIGMA_POS_M)
    # the position's steps are the velocity's: the radii here and pyins' agree to millimetres
    np.testing.assert_allclose(log.displacement_ned_m(), np.diff(rows[:, 0])[:, None] * rows[1:, 4:7], atol=2e-3)


def test_a_noisy_drive_that_brakes_and_turns_is_not_refused(tmp_path):
    """A car's drive: 2 m/s^2 braking and accelerating, turning through 90 deg and back, with the
    receiver's noise (1 m, 0.05 m/s, seeded) on every fix: the consistency check passes it."""
    def velocity(t):
        speed = 10.0 + 5.0 * np.sin(0.4 * t)                # +-2 m/s^2
        heading = 0.5 * np.pi * np.sin(0.05 * t) ** 2      # 0 .. 90 deg and back
        return np.array([speed * np.cos(heading), speed * np.sin(heading), 0.0])

    rows = drive(120.0, v_ned=velocity)
    rng = np.random.default_rng(7)
    noisy = rows.copy()
    noisy[:, 1] += np.degrees(rng.normal(0, 1.0, len(rows)) / 6.37e6)
    noisy[:, 2] += np.degrees(rng.normal(0, 1.0, len(rows)) / 4.5e6)
    noisy[:, 3] += rng.normal(0, 1.0, len(rows))
    noisy[:, 4:7] += rng.normal(0, 0.05, (len(rows), 3))
    log = read_gnss_csv(write(tmp_path / "car.csv", noisy), sigma_pos_m=1.0, sigma_vel_m_s=0.05)
    assert log.fixes == len(rows)


def test_sigma_columns_are_used_and_conflict_with_given_figures(tmp_path):
    rows = drive(10.0)
    with_sigmas = np.column_stack([rows, np.full(len(rows), 1.0), np.full(len(rows), 0.05)])
    path = write(tmp_path / "s.csv", with_sigmas, HEADER + ",sigma_pos (m),sigma_vel (m/s)")
    log = read_gnss_csv(path)
    assert log.sigma_source == "the log's columns" and np.all(log.sigma_vel_m_s == 0.05)
    with pytest.raises(InputError, match=r"^sigma_pos_m, sigma_vel_m_s: the log .* has its own sigma_pos \(m\) column"):
        read_gnss_csv(path, sigma_pos_m=2.0)
    assert read_gnss_csv(write(tmp_path / "g.csv", rows), 1.5, 0.2).sigma_source == "given"


@pytest.mark.parametrize("fault, needle", [
    ("header", "no column 'vel_d (m/s)'"),
    ("no fix", "row 12 (t = 2 s): no fix (lat (deg) is empty)"),
    ("order", "row 12: time 1.8 s after 2 s (stamps out of order or repeated)"),
    ("jump", "from 1.8 to 2 s the position moves"),
    ("velocity", "its velocity says"),
    ("pole", "row 3, lat (deg): 95 must lie strictly between -90 and 90"),
    ("text", "row 5, vel_e (m/s): 'fast' is not a number"),
])
def test_each_fault_of_a_receivers_log_gets_one_line_naming_it(tmp_path, fault, needle):
    rows = drive(20.0)
    header, blank = HEADER, None
    if fault == "header":
        header, rows = HEADER.rsplit(",", 1)[0], rows[:, :6]
    elif fault == "no fix":
        blank = (10, 1)
    elif fault == "order":
        rows[[9, 10]] = rows[[10, 9]]
    elif fault == "jump":
        rows[10:, 1] += np.degrees(30.0 / 6.37e6)   # 30 m north from one fix on
    elif fault == "velocity":
        rows[:, 5] *= 2.0                          # the east velocity twice the position's motion
    elif fault == "pole":
        rows[1, 1] = 95.0
    path = write(tmp_path / "bad.csv", rows, header, blank)
    if fault == "text":
        lines = path.read_text().splitlines()
        fields = lines[4].split(",")
        fields[5] = "fast"
        lines[4] = ",".join(fields)
        path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as info:
        read_gnss_csv(path)
    text = str(info.value)
    assert needle in text and str(path) in text and "\n" not in text


def test_an_outage_is_read_and_named_not_refused(tmp_path):
    """3.2 s without a fix in a 5 Hz log (a bridge): the log is read whole, the outage is named with
    its span, and the position check does not compare across it."""
    rows = drive(20.0)
    rows = np.vstack([rows[:11], rows[26:]])
    log = read_gnss_csv(write(tmp_path / "outage.csv", rows, HEADER, None))
    assert log.fixes == len(rows)
    assert outages(log.time_s) == [(pytest.approx(2.0), pytest.approx(5.2))]
