"""A GNSS log beside an IMU log: position and NED velocity over time, with their 1 sigma, checked.

The csv (time on the IMU's clock) has the header ``time (s), lat (deg), lon (deg), height (m),
vel_n (m/s), vel_e (m/s), vel_d (m/s)`` and optionally ``sigma_pos (m)`` and ``sigma_vel (m/s)``
(each row's 1 sigma, per axis); without them every row takes the figures given
(``sigma_pos_m``, ``sigma_vel_m_s``) or DEFAULT_SIGMA_POS_M and DEFAULT_SIGMA_VEL_M_S.

What a receiver's log gets wrong is refused in one line naming the row, its time and the value:
a row without a fix (a position or velocity not a number), stamps out of order or repeated, and
a position that moves other than its velocity says (over one interval: a jump; over spans of
CONSISTENCY_SPAN_S: a velocity that is not the position's derivative), in metres north, east,
down by the meridian and prime-vertical radii of WGS-84, beyond CONSISTENCY_SIGMAS of what the
two sigmas allow (:func:`check_consistency`; the spans that hold an outage, an interval longer
than GAP_FACTOR of the median one, are not compared: across it the velocity's trapezoid says
nothing).  An outage itself is what a receiver under a bridge does: :func:`outages` names them
and the alignment predicts across.

What ``align --gnss`` and ``launch --gnss`` read (a live receiver's fixes become a GnssLog too:
runtime/transport/gnssstream.py).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.earth import principal_radii_m

COLUMNS = ("time (s)", "lat (deg)", "lon (deg)", "height (m)", "vel_n (m/s)", "vel_e (m/s)", "vel_d (m/s)")
SIGMA_COLUMNS = ("sigma_pos (m)", "sigma_vel (m/s)")
DEFAULT_SIGMA_POS_M = 2.5       # a single-frequency receiver's horizontal 1 sigma, m
DEFAULT_SIGMA_VEL_M_S = 0.1     # its Doppler velocity's 1 sigma, m/s
GAP_FACTOR = 5.0                # an interval this many times the median one is a gap
CONSISTENCY_SIGMAS = 6.0        # a position step beyond this many sigmas of its velocity's is a jump
CONSISTENCY_SPAN_S = 10.0       # ... over single intervals and over spans this long (a velocity off by a bias shows there)


@dataclass(frozen=True)
class GnssLog:
    """time_s (N,) s on the IMU's clock; lat_deg, lon_deg (N,) deg; height_m (N,) m; vel_ned_m_s
    (N, 3); sigma_pos_m, sigma_vel_m_s (N,) each row's 1 sigma per axis (from the log, or the
    figures given: ``sigma_source``)."""

    source: str
    time_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    height_m: np.ndarray
    vel_ned_m_s: np.ndarray
    sigma_pos_m: np.ndarray
    sigma_vel_m_s: np.ndarray
    sigma_source: str

    @property
    def fixes(self) -> int:
        return len(self.time_s)

    def table(self) -> np.ndarray:
        """(N, 9): the fixes as the csv's columns, COLUMNS then SIGMA_COLUMNS."""
        return np.column_stack([self.time_s, self.lat_deg, self.lon_deg, self.height_m, self.vel_ned_m_s,
                                self.sigma_pos_m, self.sigma_vel_m_s])

    @classmethod
    def from_table(cls, source: str, table: np.ndarray, sigma_source: str) -> "GnssLog":
        """The GnssLog of :meth:`table`'s rows (N, 9), the same numbers."""
        rows = np.asarray(table, dtype=float).reshape(-1, len(COLUMNS) + len(SIGMA_COLUMNS))
        return cls(source, rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4:7], rows[:, 7], rows[:, 8],
                   sigma_source)

    def displacement_ned_m(self) -> np.ndarray:
        """(N - 1, 3) m: each interval's position change north, east, down (at the mean latitude and
        height of its ends)."""
        lat_mid = 0.5 * (self.lat_deg[1:] + self.lat_deg[:-1])
        h_mid = 0.5 * (self.height_m[1:] + self.height_m[:-1])
        m_h, n_h = principal_radii_m(lat_mid, h_mid)
        return np.column_stack([np.radians(np.diff(self.lat_deg)) * m_h,
                                np.radians(np.diff(self.lon_deg)) * n_h * np.cos(np.radians(lat_mid)),
                                -np.diff(self.height_m)])


def read_gnss_csv(path: str | Path, sigma_pos_m: float | None = None, sigma_vel_m_s: float | None = None) -> GnssLog:
    """Read and check a GNSS csv (the module docstring); the sigmas given replace the defaults
    where the log has no sigma columns (and are refused where it has)."""
    p = Path(path)
    try:
        with p.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"GNSS log: cannot read {str(path)!r} ({exc})") from None
    if not rows:
        raise InputError(f"GNSS log {p}: empty")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"GNSS log {p}: no column {missing[0]!r}; the header needs {', '.join(COLUMNS)}")
    unknown = [h for h in header if h not in COLUMNS + SIGMA_COLUMNS]
    if unknown:
        raise InputError(f"GNSS log {p}: unknown column {unknown[0]!r}; known: {', '.join(COLUMNS + SIGMA_COLUMNS)}")
    body = rows[1:]
    if len(body) < 2:
        raise InputError(f"GNSS log {p}: {len(body)} fix(es); at least 2 needed")
    table = np.full((len(body), len(header)), np.nan)
    for r, row in enumerate(body):
        if len(row) != len(header):
            raise InputError(f"GNSS log {p}: row {r + 2} has {len(row)} fields, the header {len(header)}")
        for c, text in enumerate(row):
            try:
                table[r, c] = float(text) if text.strip() else math.nan
            except ValueError:
                raise InputError(f"GNSS log {p}: row {r + 2}, {header[c]}: {text!r} is not a number") from None
    col = {h: table[:, i] for i, h in enumerate(header)}
    t = col["time (s)"]
    for r in range(len(body)):
        bad = [h for h in COLUMNS if not math.isfinite(col[h][r])]
        if bad:
            raise InputError(f"GNSS log {p}: row {r + 2} (t = {t[r]:g} s): no fix ({bad[0]} is "
                             f"{body[r][header.index(bad[0])].strip() or 'empty'})")
    check_fix_times(f"GNSS log {p}", t, col["lat (deg)"], lambda r: f"row {r + 2}")
    has_sigmas = [c for c in SIGMA_COLUMNS if c in header]
    if has_sigmas and (sigma_pos_m is not None or sigma_vel_m_s is not None):
        raise InputError(f"sigma_pos_m, sigma_vel_m_s: the log {p} has its own {has_sigmas[0]} column; give one of them")
    pos_given, vel_given = given_sigmas(sigma_pos_m, sigma_vel_m_s)
    n = len(t)
    sig_pos = col.get("sigma_pos (m)", np.full(n, pos_given))
    sig_vel = col.get("sigma_vel (m/s)", np.full(n, vel_given))
    for name, values in (("sigma_pos (m)", sig_pos), ("sigma_vel (m/s)", sig_vel)):
        bad = np.flatnonzero(~(values > 0))
        if bad.size:
            r = int(bad[0])
            raise InputError(f"GNSS log {p}: row {r + 2}, {name}: {values[r]:g} must be > 0")
    source = "the log's columns" if has_sigmas else ("given" if sigma_pos_m is not None or sigma_vel_m_s is not None
                                                     else "defaults")
    log = GnssLog(str(p), t, col["lat (deg)"], col["lon (deg)"], col["height (m)"],
                  np.column_stack([col["vel_n (m/s)"], col["vel_e (m/s)"], col["vel_d (m/s)"]]), sig_pos, sig_vel,
                  source)
    check_consistency(log)
    return log


def outages(time_s: np.ndarray) -> list[tuple[float, float]]:
    """The spans (start_s, end_s) between fixes longer than GAP_FACTOR times the median interval."""
    dt = np.diff(time_s)
    if not len(dt):
        return []
    limit = GAP_FACTOR * float(np.median(dt))
    return [(float(time_s[i]), float(time_s[i + 1])) for i in np.flatnonzero(dt > limit)]


def check_fix_times(source: str, t: np.ndarray, lat_deg: np.ndarray | None, where) -> None:
    """Stamps increasing, latitudes (None: none, a velocity topic's stamps) inside the poles;
    ``where(r)`` names fix r in the error (a csv's row, a bag's message)."""
    dt = np.diff(t)
    back = np.flatnonzero(dt <= 0)
    if back.size:
        r = int(back[0]) + 1
        raise InputError(f"{source}: {where(r)}: time {t[r]:g} s after {t[r - 1]:g} s (stamps out of order "
                         "or repeated)")
    bad_lat = np.flatnonzero(np.abs(lat_deg) >= 90.0) if lat_deg is not None else ()
    if len(bad_lat):
        r = int(bad_lat[0])
        raise InputError(f"{source}: {where(r)}, lat (deg): {lat_deg[r]:g} must lie strictly between -90 and 90")


def given_sigmas(sigma_pos_m: float | None, sigma_vel_m_s: float | None) -> tuple[float, float]:
    """The sigmas given, or the defaults; each checked positive."""
    pos_given = DEFAULT_SIGMA_POS_M if sigma_pos_m is None else sigma_pos_m
    vel_given = DEFAULT_SIGMA_VEL_M_S if sigma_vel_m_s is None else sigma_vel_m_s
    for name, value in (("sigma_pos_m", pos_given), ("sigma_vel_m_s", vel_given)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"{name}: {value!r} must be a positive number")
    return pos_given, vel_given


def check_consistency(log: GnssLog) -> None:
    """The position's change over each interval, and over each span of about CONSISTENCY_SPAN_S,
    against the velocity's (the trapezoid of its fixes), per axis, within CONSISTENCY_SIGMAS of
    sqrt(sigma_pos(start)^2 + sigma_pos(end)^2 + (sigma_vel dt / 2)^2 summed over the span's
    intervals) plus what a changing acceleration may leave (half the velocities' change times the
    interval, summed); else refused naming the span and the axis.  One interval finds a jump;
    a span finds a velocity that is not the position's derivative (a bias the position's noise
    hides over one interval)."""
    dt = np.diff(log.time_s)
    v = log.vel_ned_m_s

    def running(per_interval: np.ndarray) -> np.ndarray:
        """Its sums from fix 0 to each fix (fix 0: zero): a span's sum is a difference of two."""
        return np.concatenate([np.zeros((1, *per_interval.shape[1:])), np.cumsum(per_interval, axis=0)])

    moved_to = running(log.displacement_ned_m())
    said_to = running(0.5 * (v[1:] + v[:-1]) * dt[:, None])               # the trapezoid of the velocity
    slack_to = running(0.5 * np.abs(v[1:] - v[:-1]) * dt[:, None])
    vel_var_to = running(0.25 * (log.sigma_vel_m_s[1:] ** 2 + log.sigma_vel_m_s[:-1] ** 2) * dt ** 2)
    stride_span = max(1, int(round(CONSISTENCY_SPAN_S / float(np.median(dt)))))
    gaps_to = running((dt > GAP_FACTOR * float(np.median(dt))).astype(float))
    for stride in sorted({1, min(stride_span, len(dt))}):
        i = np.arange(len(log.time_s) - stride)
        j = i + stride
        whole = gaps_to[j] == gaps_to[i]                      # the spans without an outage in them
        i, j = i[whole], j[whole]
        if not len(i):
            continue
        moved, said = moved_to[j] - moved_to[i], said_to[j] - said_to[i]
        sigma = np.sqrt(log.sigma_pos_m[i] ** 2 + log.sigma_pos_m[j] ** 2 + vel_var_to[j] - vel_var_to[i])
        off = np.abs(moved - said) - (CONSISTENCY_SIGMAS * sigma[:, None] + slack_to[j] - slack_to[i])
        if np.any(off > 0):
            r, axis = np.unravel_index(int(np.argmax(off)), off.shape)
            raise InputError(f"GNSS log {log.source}: from {log.time_s[i[r]]:g} to {log.time_s[j[r]]:g} s the position "
                             f"moves {moved[r, axis]:.3g} m {'north east down'.split()[axis]}, its velocity says "
                             f"{said[r, axis]:.3g} m (a jump, or a velocity that is not the position's derivative)")


def write_gnss_csv(log: GnssLog, path: str | Path) -> Path:
    """Write ``log`` as the csv :func:`read_gnss_csv` reads, its sigma columns included."""
    path = Path(path)
    np.savetxt(path, log.table(), delimiter=",", header=",".join(COLUMNS + SIGMA_COLUMNS), comments="", fmt="%.12f")
    return path
