"""Kalibr's ``imu.yaml``: the IMU noise the robotics ecosystem exchanges (Kalibr, OpenVINS, VINS;
allan_variance_ros writes it).

Its figures are continuous-time densities, per axis, SI (Kalibr wiki, "IMU Noise Model"):

=============================== ============== ==================================================
key                             unit           odfdist
=============================== ============== ==================================================
``gyroscope_noise_density``     rad/s/rt-Hz    angle random walk N: ``gyro_arw_deg_rt_h`` = N * 180/pi * 60
``accelerometer_noise_density`` m/s^2/rt-Hz    velocity random walk: ``accel_vrw_ug_rt_hz`` = value / 9.80665e-6
``gyroscope_random_walk``       rad/s^2/rt-Hz  the Allan fit's rate random walk K (its K tau / 3 term)
``accelerometer_random_walk``   m/s^3/rt-Hz    the same for the accelerometers
``update_rate``                 Hz             the log's sample rate (the densities' discretization)
``rostopic``                    (text)         the bag's Imu topic
=============================== ============== ==================================================

Kalibr models the biases as random walks from an unknown start and states no turn-on bias;
an alignment's 1 sigma needs one (the level's is the accelerometer bias over g).  So odfdist
writes and reads two keys of its own beside Kalibr's, ``gyro_bias_deg_h`` and
``accel_bias_ug`` (Kalibr and its readers take only their own keys); a file without them takes
the turn-on biases of the preset grade nearest in angle random walk and says so in the grade's
name.  The random walks enter the alignment in motion (the bias states' noise); at rest, over
the T seconds of an alignment they move a bias by K rt(T), small beside a turn-on bias, and the
model holds each bias a random constant.

The file is a flat YAML mapping of scalars; this module reads that much YAML (comments, quoted
strings) and refuses anything else naming the line, so the runtime needs no YAML library.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..model.checks import check_number
from ..model.units import DEG, UG
from .grade import PRESETS, Grade

NUMBER_KEYS = ("accelerometer_noise_density", "accelerometer_random_walk", "gyroscope_noise_density",
               "gyroscope_random_walk", "update_rate")
BIAS_KEYS = ("gyro_bias_deg_h", "accel_bias_ug")   # odfdist's own, beside Kalibr's
DEFAULT_TOPIC = "/imu0"                            # Kalibr's example topic, where the log had none


@dataclass(frozen=True)
class KalibrNoise:
    """An imu.yaml's figures (units in the module docstring); gyro_bias_deg_h, accel_bias_ug:
    odfdist's turn-on biases (1 sigma), None where the file has none."""

    accelerometer_noise_density: float
    accelerometer_random_walk: float
    gyroscope_noise_density: float
    gyroscope_random_walk: float
    update_rate: float
    rostopic: str = DEFAULT_TOPIC
    gyro_bias_deg_h: float | None = None
    accel_bias_ug: float | None = None

    def to_yaml(self, comments: dict[str, str] | None = None) -> str:
        """The file, in allan_variance_ros's layout (accelerometer, gyroscope, then topic and rate);
        ``comments``: a note per key."""
        notes = comments or {}

        def line(key: str, value) -> str:
            text = f"'{value}'" if isinstance(value, str) else f"{value:.6g}"
            return f"{key}: {text}" + (f"  # {notes[key]}" if key in notes else "")

        rows = ["#Accelerometer", line("accelerometer_noise_density", self.accelerometer_noise_density),
                line("accelerometer_random_walk", self.accelerometer_random_walk), "", "#Gyroscope",
                line("gyroscope_noise_density", self.gyroscope_noise_density),
                line("gyroscope_random_walk", self.gyroscope_random_walk), "",
                line("rostopic", self.rostopic), line("update_rate", self.update_rate)]
        biases = [line(k, getattr(self, k)) for k in BIAS_KEYS if getattr(self, k) is not None]
        if biases:
            rows += ["", "#odfdist: turn-on biases, 1 sigma per axis (Kalibr reads none of these)"] + biases
        return "\n".join(rows) + "\n"


def _scalar(text: str, source: str, number: int) -> str:
    """A YAML scalar less its comment and quotes."""
    text = text.strip()
    if text[:1] in ("'", '"'):
        quote = text[0]
        end = text.find(quote, 1)
        if end < 0:
            raise InputError(f"{source}: line {number}: an unclosed {quote} quote")
        return text[1:end]
    return text.split(" #", 1)[0].split("\t#", 1)[0].strip()


def read_kalibr(path: str | Path) -> KalibrNoise:
    """An imu.yaml by path; one line naming the key, line or value where it is not one."""
    p = Path(path)
    source = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"`grade`: {source!r}: not a readable text file ({exc.__class__.__name__})") from None
    values: dict[str, str] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        body = raw.strip()
        if not body or body.startswith("#") or body == "---":
            continue
        key, colon, rest = body.partition(":")
        if not colon or raw[:1].isspace() or not key.strip().replace("_", "").isalnum():
            raise InputError(f"{source}: line {number}: {raw.strip()[:60]!r} is not a 'key: value' line of a flat "
                             "Kalibr imu.yaml")
        values[key.strip()] = _scalar(rest, source, number)
    missing = [k for k in NUMBER_KEYS if k not in values]
    if missing:
        raise InputError(f"{source}: missing {missing} (a Kalibr imu.yaml has {list(NUMBER_KEYS) + ['rostopic']})")
    known = set(NUMBER_KEYS) | set(BIAS_KEYS) | {"rostopic"}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InputError(f"{source}: unknown key(s) {unknown}; known: {sorted(known)}")
    numbers = {}
    for key in NUMBER_KEYS + tuple(k for k in BIAS_KEYS if k in values):
        try:
            number = float(values[key])
        except ValueError:
            raise InputError(f"{source}: {key}: {values[key]!r} is not a number") from None
        numbers[key] = check_number(number, f"{source}: {key}", minimum=0, strict=True)
    return KalibrNoise(**numbers, rostopic=values.get("rostopic", DEFAULT_TOPIC))


def grade_from_kalibr(noise: KalibrNoise, source: str) -> Grade:
    """The alignment's grade from an imu.yaml: its noise densities, and its turn-on biases where the
    file has odfdist's keys, else those of the preset nearest in angle random walk (named)."""
    arw = noise.gyroscope_noise_density / DEG * 60.0
    vrw = noise.accelerometer_noise_density / UG
    name = Path(source).stem
    gyro_bias, accel_bias = noise.gyro_bias_deg_h, noise.accel_bias_ug
    if gyro_bias is None or accel_bias is None:
        nearest = min(PRESETS.values(), key=lambda g: abs(math.log(g.gyro_arw_deg_rt_h / arw)))
        gyro_bias = nearest.gyro_bias_deg_h if gyro_bias is None else gyro_bias
        accel_bias = nearest.accel_bias_ug if accel_bias is None else accel_bias
        name = f"{name} (Kalibr; turn-on biases of the {nearest.name} grade)"
    return Grade(name, gyro_bias, arw, accel_bias, vrw,
                 gyro_bias_rw_deg_h_rt_h=noise.gyroscope_random_walk / DEG * 3600.0 * 60.0,
                 accel_bias_rw_ug_rt_s=noise.accelerometer_random_walk / UG)


def measured_kalibr(noise, dt_s: float, topic: str | None, grade: Grade) -> tuple[KalibrNoise, dict[str, str]]:
    """The imu.yaml of a log's measured noise (imu.allan.NoiseReport, the largest axis of each
    sensor), the turn-on biases from ``grade``; and a note per key saying where each came from."""
    notes = {}
    walks = {}
    for sensor, key in (("gyro", "gyroscope_random_walk"), ("accel", "accelerometer_random_walk")):
        axes = noise.sensor(sensor)
        seen = [a for a in axes if a.terms["rate_random_walk"].tau_range_s is not None]
        if len(seen) == len(axes):
            walks[key] = max(a.terms["rate_random_walk"].value for a in axes)
            notes[key] = "the Allan fit's rate random walk, largest axis"
        else:   # K^2 tau / 3 <= sigma^2(tau) at every tau: the bound the log sets
            walks[key] = max(float((a.adev * (3.0 / a.taus_s) ** 0.5).min()) for a in axes)
            notes[key] = (f"an upper bound: the log ({noise.duration_s:g} s) shows no rate random walk on "
                          f"{len(axes) - len(seen)} of its axes")
    for key in ("gyroscope_noise_density", "accelerometer_noise_density"):
        sensor = "gyro" if key.startswith("gyro") else "accel"
        notes[key] = "the Allan fit's white noise, largest axis" if noise.resolved(sensor) else \
            "an upper bound: the log's deviation is not the noise alone (the base moved)"
    notes["gyro_bias_deg_h"] = notes["accel_bias_ug"] = f"from grade {grade.name}: no single log shows the turn-on bias"
    if topic is None:
        notes["rostopic"] = "the log has no topic: set the one your bag records"
    return KalibrNoise(noise.vrw_m_s_rt_s, walks["accelerometer_random_walk"], noise.arw_rad_rt_s,
                       walks["gyroscope_random_walk"], 1.0 / dt_s, topic or DEFAULT_TOPIC,
                       grade.gyro_bias_deg_h, grade.accel_bias_ug), notes
