"""IMU logs in the formats the field uses, read into one form: :class:`ImuLog`.

Conventions of the result: body axes forward-right-down (FRD), navigation frame
north-east-down (NED), time in s, gyro and accelerometer either as rates (rad/s, m/s^2)
or as increments over the preceding interval (rad, m/s) (``sensor_type``).

Formats (``--format``):

``csv``
    A CSV file with a header naming the columns ``time, gyro_x, gyro_y, gyro_z, accel_x,
    accel_y, accel_z`` (python-ins / pyins column names), body FRD.  A unit may follow a
    name in parentheses, ``gyro_x (deg/s)``, and is honoured: gyro rates rad/s, deg/s,
    deg/h; gyro increments rad, deg; accelerometer rates m/s^2, g, mg; accelerometer
    increments m/s.  Without a unit: SI.  Rates or increments by ``--sensor-type``.
``gnss-ins-sim``
    The output folder of the gnss-ins-sim simulator: ``time.csv`` (``time (sec)``),
    ``gyro-0.csv`` (``gyro_x (deg/s)``, ...), ``accel-0.csv`` (``accel_x (m/s^2)``, ...),
    rates, body FRD, NED, gyro including Earth rate; ``ref_att_euler.csv`` (``ref_Yaw
    (deg)``, ``ref_Pitch (deg)``, ``ref_Roll (deg)``) and ``ref_pos.csv`` (``ref_pos_lat
    (deg)``, ``ref_pos_lon (deg)``, ``ref_pos_alt (m)``) are read as truth where present.
``psins``
    The PSINS array ``[wm_x wm_y wm_z vm_x vm_y vm_z t]``: increments in rad and m/s, body
    right-front-up (RFU), navigation frame east-north-up; whitespace text, ``.npy`` or
    ``.mat`` (the one 7-column numeric array in it).  Converted to FRD here.

``rosbag``
    A ROS bag (ROS 1 ``.bag``; rosbag2 folder, ``.mcap`` or ``.db3``): one
    ``sensor_msgs/msg/Imu`` topic (``--topic``), rates, body forward-left-up (REP-103) unless
    the frame_id ends in ``_ned``; read by :mod:`.rosbag` with the optional ``rosbags`` package.

``auto`` tells them apart: a ``.bag``/``.mcap``/``.db3`` file or a folder with metadata.yaml is
a ROS bag, another folder is gnss-ins-sim, a ``.npy``/``.mat`` file or a text file of seven
numbers a row is PSINS, a CSV with a header is csv.

Every check names the file, the row or column and the value: missing columns, NaN or
Inf, time not increasing, gaps or uneven sampling beyond ``SAMPLING_TOLERANCE`` of the
median interval, and an accelerometer magnitude far from gravity (the wrong unit, or
increments read as rates).
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.units import DEG
from .samples import AXES, TO_FRD, ImuLog, Truth, from_frd, to_frd

# the samples' types re-exported: every reader's caller imports them here
__all__ = [
    "AXES", "CSV_COLUMNS", "DEG", "FORMATS", "MAX_SAMPLE_INTERVAL_S", "SAMPLING_TOLERANCE", "SENSOR_TYPES",
    "STANDARD_GRAVITY", "TO_FRD", "TRUTH_SUFFIX", "UNITS", "WRITABLE_FORMATS", "ImuLog", "Truth", "check_log",
    "crop_log", "detect_format", "from_frd", "read_log", "to_frd",
]

FORMATS = ("auto", "csv", "gnss-ins-sim", "psins", "rosbag")
WRITABLE_FORMATS = ("csv", "gnss-ins-sim", "psins", "rosbag")
SENSOR_TYPES = ("rate", "increment")
CSV_COLUMNS = ("time", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
SAMPLING_TOLERANCE = 0.05     # an interval off the median by more than this fraction is an error
STANDARD_GRAVITY = 9.80665

#: unit -> factor to SI, by (sensor, sensor type)
UNITS = {
    ("gyro", "rate"): {"rad/s": 1.0, "deg/s": DEG, "deg/h": DEG / 3600.0, "dph": DEG / 3600.0},
    ("gyro", "increment"): {"rad": 1.0, "deg": DEG},
    ("accel", "rate"): {"m/s^2": 1.0, "m/s2": 1.0, "g": STANDARD_GRAVITY, "mg": STANDARD_GRAVITY / 1e3},
    ("accel", "increment"): {"m/s": 1.0},
    ("time", None): {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6},
}
MAX_SAMPLE_INTERVAL_S = 0.5   # no strapdown IMU samples slower than 2 Hz: a longer interval is a wrong time unit


# ---------------------------------------------------------------- reading
def read_log(path: str | Path, fmt: str = "auto", sensor_type: str | None = None, axes: str | None = None,
             topic: str | None = None, growing: bool = False, even: bool = True) -> ImuLog:
    """Read and check one IMU log; ``sensor_type`` None: the format's own (csv: rate); ``axes``: the
    body axes of a csv log (frd, flu, rfu; None: frd) or of a bag's messages (None: from their
    frame_id), turned into FRD here; ``topic``: a bag's Imu topic (None: its only one); ``growing``:
    a csv still being written (a live stream's spool): only its whole lines are read, the last one
    being half written; ``even`` False: the stamps may jitter and drift (an alignment in motion
    integrates each interval as it is: :func:`check_log`)."""
    if axes is not None and axes not in AXES:
        raise InputError(f"`axes`: {axes!r} is not one of {list(AXES)}")
    if fmt not in FORMATS:
        raise InputError(f"`fmt`: {fmt!r} is not one of {list(FORMATS)}")
    if sensor_type is not None and sensor_type not in SENSOR_TYPES:
        raise InputError(f"`sensor_type`: {sensor_type!r} is not one of {list(SENSOR_TYPES)}")
    p = Path(path)
    if not p.exists():
        raise InputError(f"IMU log: {str(path)!r} does not exist")
    if fmt == "auto":
        fmt = detect_format(p)
    if topic is not None and fmt != "rosbag":
        raise InputError(f"`topic`: {topic!r}: a {fmt} log has no topics; `topic` is for a ROS bag")
    if fmt == "rosbag":
        if sensor_type == "increment":
            raise InputError("`sensor_type`: a sensor_msgs/Imu message holds rates (rad/s, m/s^2), not increments")
        from .rosbag import read_rosbag

        log = _with_sidecar_truth(read_rosbag(p, topic, axes), p)
        check_log(log, even)
        return log
    if fmt == "gnss-ins-sim":
        log = _read_gnss_ins_sim(p, sensor_type)
    elif fmt == "psins":
        log = _read_psins(p, sensor_type)
    else:
        log = _read_csv(p, sensor_type or "rate", growing)
    if axes not in (None, "frd"):
        if fmt != "csv":
            raise InputError(f"`axes`: {axes}: a {fmt} log has its own axes (docs/guide/alignment.md: conventions); `axes` is for csv")
        from dataclasses import replace

        log = replace(log, gyro=to_frd(log.gyro, axes), accel=to_frd(log.accel, axes), axes=axes)
    if fmt != "gnss-ins-sim":
        log = _with_sidecar_truth(log, p)
    check_log(log, even)
    return log


TRUTH_SUFFIX = ".truth.json"   # odfdist imu-sim writes the truth of a csv or PSINS log beside it


def _with_sidecar_truth(log: ImuLog, p: Path) -> ImuLog:
    side = Path(str(p) + TRUTH_SUFFIX)
    if not side.is_file():
        return log
    import json
    from dataclasses import replace

    try:
        data = json.loads(side.read_text(encoding="utf-8"))
        keys = ("roll_deg", "pitch_deg", "heading_deg", "lat_deg", "lon_deg", "height_m")
        truth = Truth(*(float(data[k]) if data.get(k) is not None else None for k in keys))
    except (OSError, ValueError, TypeError, AttributeError) as exc:
        raise InputError(f"{side}: not a truth record ({exc})") from None
    return replace(log, truth=truth)


def detect_format(p: Path) -> str:
    from .rosbag import is_bag   # on use: its ROS frames load scipy, which a service that reads no log never needs

    if is_bag(p):
        return "rosbag"
    if p.is_dir():
        if (p / "gyro-0.csv").is_file() and (p / "accel-0.csv").is_file():
            return "gnss-ins-sim"
        held = sorted(q.name for q in p.iterdir())
        listing = ", ".join(held[:6]) + (f" and {len(held) - 6} more" if len(held) > 6 else "") if held else "nothing"
        raise InputError(f"IMU log: {str(p)!r} is a folder but neither a ROS 2 bag (metadata.yaml beside its .db3 or "
                         f".mcap) nor gnss-ins-sim output (gyro-0.csv, accel-0.csv); it holds {listing}")
    if p.suffix.lower() in (".npy", ".mat"):
        return "psins"
    first = _first_line(p)
    tokens = first.replace(",", " ").split()
    if not all(_is_float(tok) for tok in tokens):
        return "csv"          # a header
    if len(tokens) == 7:
        return "psins"
    raise InputError(f"IMU log: {str(p)!r}: cannot tell its format from its first line {first[:60]!r}; "
                     f"give `fmt` ({', '.join(FORMATS[1:])})")


def _first_line(p: Path) -> str:
    try:
        with open(p, encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.strip() and not line.lstrip().startswith(("#", "%")):
                    return line.strip()
    except OSError as exc:
        raise InputError(f"IMU log: cannot read {str(p)!r}: {exc.strerror}") from None
    raise InputError(f"IMU log: {str(p)!r} is empty")


def _split_header(name: str) -> tuple[str, str | None]:
    """'gyro_x (deg/s)' -> ('gyro_x', 'deg/s')."""
    m = re.fullmatch(r"\s*([^()]+?)\s*(?:\(([^()]*)\))?\s*", name)
    if not m:
        return name.strip(), None
    return m.group(1).strip(), (m.group(2).strip() if m.group(2) else None)


def _unit_factor(source: str, column: str, unit: str | None, sensor: str, sensor_type: str | None) -> float:
    table = UNITS[(sensor, sensor_type)]
    if unit is None:
        return 1.0
    if unit not in table:
        hint = ""
        other = "increment" if sensor_type == "rate" else "rate"
        if sensor != "time" and unit in UNITS[(sensor, other)]:
            hint = f" (a {other} unit: is `sensor_type` {other} meant?)"
        raise InputError(f"{source}: column {column!r}: unit {unit!r} is not one of {list(table)}{hint}")
    return table[unit]


def _numeric_table(source: str, path: Path, rows_iter, ncols: int, first_row: int) -> np.ndarray:
    data = []
    for r, row in enumerate(rows_iter, start=first_row):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != ncols:
            raise InputError(f"{source}: row {r}: {len(row)} values, the header has {ncols}")
        try:
            data.append([float(c) for c in row])
        except ValueError:
            bad = next(c for c in row if not _is_float(c))
            raise InputError(f"{source}: row {r}: {bad!r} is not a number") from None
    if not data:
        raise InputError(f"{source}: no data rows")
    return np.array(data)


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def _read_header_csv(path: Path, growing: bool = False) -> tuple[list[str], np.ndarray]:
    source = str(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            text = f.read()
        if growing:   # the lines up to the last newline: the one after it is still being written
            text = text[:text.rfind("\n") + 1]
        reader = csv.reader(io.StringIO(text, newline=""))
        header = next(reader, None)
        if header is None:
            raise InputError(f"{source}: empty file")
        table = _numeric_table(source, path, reader, len(header), 2)
    except OSError as exc:
        raise InputError(f"IMU log: cannot read {source!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"{source}: not a text file") from None
    return header, table


def _columns(source: str, header: list[str], table: np.ndarray, wanted: tuple[str, ...],
             sensor_type: str | None) -> dict[str, np.ndarray]:
    by_name = {}
    for i, raw in enumerate(header):
        name, unit = _split_header(raw)
        by_name[name] = (i, unit, raw)
    out = {}
    for col in wanted:
        if col not in by_name:
            raise InputError(f"{source}: no column {col!r}; the header has: {', '.join(h.strip() for h in header)}")
        i, unit, raw = by_name[col]
        sensor = col.split("_")[0] if col != "time" else "time"
        factor = _unit_factor(source, raw.strip(), unit, sensor, None if sensor == "time" else sensor_type)
        out[col] = table[:, i] * factor
    return out


def _read_csv(path: Path, sensor_type: str, growing: bool = False) -> ImuLog:
    if path.is_dir():
        raise InputError(f"IMU log: {str(path)!r} is a folder; `fmt` csv reads a file")
    header, table = _read_header_csv(path, growing)
    cols = _columns(str(path), header, table, CSV_COLUMNS, sensor_type)
    _check_finite(str(path), table, header)
    return ImuLog(cols["time"], np.column_stack([cols[c] for c in CSV_COLUMNS[1:4]]),
                  np.column_stack([cols[c] for c in CSV_COLUMNS[4:]]), sensor_type, str(path), "csv")


def _read_gnss_ins_sim(folder: Path, sensor_type: str | None) -> ImuLog:
    if sensor_type == "increment":
        raise InputError("`sensor_type`: gnss-ins-sim writes rates (deg/s, m/s^2), not increments")
    if not folder.is_dir():
        raise InputError(f"IMU log: {str(folder)!r}: `fmt` gnss-ins-sim reads the simulator's output folder")
    parts = {}
    for name, wanted in (("time.csv", ("time",)), ("gyro-0.csv", ("gyro_x", "gyro_y", "gyro_z")),
                         ("accel-0.csv", ("accel_x", "accel_y", "accel_z"))):
        f = folder / name
        if not f.is_file():
            raise InputError(f"IMU log: {str(folder)!r} has no {name}")
        header, table = _read_header_csv(f)
        _check_finite(str(f), table, header)
        parts.update(_columns(str(f), header, table, wanted, "rate"))
    n = {len(v) for v in parts.values()}
    if len(n) != 1:
        raise InputError(f"IMU log: {str(folder)!r}: time.csv, gyro-0.csv and accel-0.csv have {sorted(n)} rows")
    truth = Truth()
    att, pos = folder / "ref_att_euler.csv", folder / "ref_pos.csv"
    values = {}
    for f, names in ((att, ("ref_Yaw", "ref_Pitch", "ref_Roll")), (pos, ("ref_pos_lat", "ref_pos_lon", "ref_pos_alt"))):
        if f.is_file():
            header, table = _read_header_csv(f)
            by = {_split_header(h)[0]: table[:, i] for i, h in enumerate(header)}
            for key in names:
                if key in by:
                    values[key] = float(by[key][-1])
    if values:
        truth = Truth(values.get("ref_Roll"), values.get("ref_Pitch"),
                      None if "ref_Yaw" not in values else values["ref_Yaw"] % 360.0,
                      values.get("ref_pos_lat"), values.get("ref_pos_lon"), values.get("ref_pos_alt"))
    return ImuLog(parts["time"], np.column_stack([parts[c] for c in ("gyro_x", "gyro_y", "gyro_z")]),
                  np.column_stack([parts[c] for c in ("accel_x", "accel_y", "accel_z")]), "rate", str(folder),
                  "gnss-ins-sim", truth)


def _read_psins(path: Path, sensor_type: str | None) -> ImuLog:
    if sensor_type == "rate":
        raise InputError("`sensor_type`: the PSINS array holds increments (rad, m/s), not rates")
    source = str(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            table = np.load(path, allow_pickle=False)
        elif suffix == ".mat":
            from scipy.io import loadmat

            arrays = [v for k, v in loadmat(path).items() if not k.startswith("__") and isinstance(v, np.ndarray)
                      and v.ndim == 2 and v.shape[1] == 7 and np.issubdtype(v.dtype, np.number)]
            if len(arrays) != 1:
                raise InputError(f"{source}: expected one numeric array of 7 columns [wm vm t], found {len(arrays)}")
            table = arrays[0]
        else:
            with open(path, encoding="utf-8") as f:
                rows = (line.replace(",", " ").split() for line in f
                        if line.strip() and not line.lstrip().startswith(("#", "%")))
                table = _numeric_table(source, path, rows, 7, 1)
    except InputError:
        raise
    except (OSError, ValueError) as exc:
        raise InputError(f"IMU log: cannot read {source!r} as a PSINS array: {exc}") from None
    table = np.asarray(table, dtype=float)
    if table.ndim != 2 or table.shape[1] != 7:
        raise InputError(f"{source}: shape {table.shape}; the PSINS array is [wm_x wm_y wm_z vm_x vm_y vm_z t], "
                         "7 columns")
    _check_finite(source, table, ["wm_x", "wm_y", "wm_z", "vm_x", "vm_y", "vm_z", "t"], 1)
    return ImuLog(table[:, 6].copy(), to_frd(table[:, 0:3], "rfu"), to_frd(table[:, 3:6], "rfu"), "increment",
                  source, "psins", axes="rfu")


def crop_log(log: ImuLog, start_s: float | None = None, end_s: float | None = None, even: bool = True) -> ImuLog:
    """The samples with start_s <= time <= end_s (the log's own time, s); None: that end of the log."""
    from dataclasses import replace

    if start_s is None and end_s is None:
        return log
    lo = -math.inf if start_s is None else start_s
    hi = math.inf if end_s is None else end_s
    keep = (log.time_s >= lo) & (log.time_s <= hi)
    if keep.sum() < 3:
        raise InputError(f"`start_s`, `end_s`: {lo:g} to {hi:g} s keeps {int(keep.sum())} samples of a log from "
                         f"{log.time_s[0]:.6g} to {log.time_s[-1]:.6g} s")
    out = replace(log, time_s=log.time_s[keep], gyro=log.gyro[keep], accel=log.accel[keep])
    check_log(out, even)
    return out


# ---------------------------------------------------------------- checks
def _check_finite(source: str, table: np.ndarray, header, first_row: int = 2) -> None:
    """Every value finite; ``first_row``: the file's row number of the table's first row."""
    bad = np.argwhere(~np.isfinite(table))
    if len(bad):
        r, c = (int(v) for v in bad[0])
        name = header[c].strip() if c < len(header) else str(c)
        raise InputError(f"{source}: row {r + first_row}, column {name!r}: {float(table[r, c])!r} "
                         "(every value must be finite)")


def check_log(log: ImuLog, even: bool = True) -> None:
    """Time increasing and (``even``) evenly sampled; specific force near gravity (the unit and the
    type right).  Not ``even``: intervals of any length but the unit's (a median beyond
    MAX_SAMPLE_INTERVAL_S); the gaps are the alignment's to name (imu.motion.checks)."""
    src = log.source
    t = log.time_s
    if len(t) < 3:
        raise InputError(f"{src}: {len(t)} samples; an alignment needs many more")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if len(bad):
        i = int(bad[0])
        raise InputError(f"{src}: time does not increase at sample {i + 1}: {t[i]:.9g} s then {t[i + 1]:.9g} s")
    median = float(np.median(dt))
    if median > MAX_SAMPLE_INTERVAL_S:
        raise InputError(f"{src}: time: the sample interval is {median:.6g} s ({1 / median:.3g} Hz), too long for "
                         "a strapdown IMU: is time in ms? say so in the header: time (ms)")
    off = np.flatnonzero(np.abs(dt - median) > SAMPLING_TOLERANCE * median) if even else ()
    if len(off):
        i = int(off[0])
        kind = "a gap" if dt[i] > median else "uneven sampling"
        raise InputError(f"{src}: {kind} at sample {i + 1} (time {t[i + 1]:.6g} s): interval {dt[i]:.6g} s, the log's "
                         f"is {median:.6g} s (tolerance {SAMPLING_TOLERANCE:.0%})")
    accel = log.accel if log.sensor_type == "rate" else log.accel / median
    magnitude = float(np.linalg.norm(accel.mean(axis=0)))
    if not 0.9 * 9.78 < magnitude < 1.1 * 9.83:
        hint = ""
        g_ratio = magnitude / STANDARD_GRAVITY
        if 0.9 < magnitude < 1.1:
            hint = " (is it in g? say so in the header: accel_x (g))"
        elif log.sensor_type == "rate" and 0.9 < magnitude / (STANDARD_GRAVITY * median) < 1.1:
            hint = " (increments read as rates? `sensor_type` increment)"
        elif log.sensor_type == "increment" and 0.9 < g_ratio * median < 1.1:
            hint = " (rates read as increments? `sensor_type` rate)"
        elif 0.9 < magnitude / (STANDARD_GRAVITY / 1e3) < 1.1:
            hint = " (is it in mg? accel_x (mg))"
        what = "mean specific force" if log.sensor_type == "rate" else "mean velocity increment / interval"
        raise InputError(f"{src}: {what} is {magnitude:.6g} m/s^2, far from gravity (about 9.8 m/s^2) for a "
                         f"vehicle standing still{hint}")


@dataclass(frozen=True)
class LogSource:
    """Where a log comes from and how it is read: ``path``, ``fmt`` (auto, csv, gnss-ins-sim,
    psins, rosbag), ``sensor_type`` (rate, increment; None: the format's own), ``axes`` (frd, flu,
    rfu; None: the format's own), a bag's ``topic``, and the part ``start_s`` .. ``end_s`` kept (the
    log's own time, s; None: that end).  :meth:`read` reads, checks and crops it (read_log,
    crop_log)."""

    path: str
    fmt: str = "auto"
    sensor_type: str | None = None
    axes: str | None = None
    topic: str | None = None
    start_s: float | None = None
    end_s: float | None = None

    @property
    def cut(self) -> bool:
        """Whether the user cut the log (then a motion inside the cut is refused, not skipped)."""
        return self.start_s is not None or self.end_s is not None

    def read(self, growing: bool = False, even: bool = True) -> ImuLog:
        """The log read, checked and cropped; ``growing``: a live stream's spool, ``even`` False: its
        stamps may jitter and drift (read_log)."""
        return crop_log(read_log(self.path, self.fmt, self.sensor_type, self.axes, self.topic, growing, even),
                        self.start_s, self.end_s, even)
