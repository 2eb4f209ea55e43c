"""The stationary INS alignment error model (psi-angle, NED) of the spec.

Derived from eq. (2-1) with position and vertical velocity dropped, and the sensor
models of eq. (2-2) appended as states:

    d uN    = 2 Omega_D vE + g phiE + nablaN
    d vE    = -2 Omega_D uN - g phiN + nablaE
    d phiN  = Omega_D phiE + epsN
    d phiE  = -Omega_D phiN + Omega_N phiD + epsE
    d phiD  = -Omega_N phiE + epsD
    d nablaI = alpha_I nablaI + w       (I = N, E)
    d epsJ   = beta_J epsJ + w          (J = N, E, D)

    z = [vE, uN] + v

Eigenvalues (eq. 4-1): 0, +-j Omega, +-2j Omega_D, alpha_N, alpha_E, beta_N, beta_E, beta_D.
"""

from __future__ import annotations

from fractions import Fraction
from typing import Mapping

import numpy as np

from ..errors import InputError
from .earth import EARTH_RATE_RAD_S, check_latitude, earth_rate_ned_exact
from .sensors import SensorModel, to_fraction
from .system import ExactMatrices, LinearStochasticSystem
from .units import LENGTH_UNIT_LABEL

#: State order: the groups of eq. (3-10), x1 (subsystem 1 only), x2 (overlapped), x3 (subsystem 2 only).
GROUP_X1 = ("vE", "phiN", "epsN", "nablaE")
GROUP_X2 = ("uN", "phiE", "phiD")
GROUP_X3 = ("epsD", "epsE", "nablaN")
STATE_NAMES = GROUP_X1 + GROUP_X2 + GROUP_X3
MEASUREMENT_NAMES = ("vE", "uN")
SENSOR_STATES = ("nablaN", "nablaE", "epsN", "epsE", "epsD")
NAVIGATION_STATES = ("uN", "vE", "phiN", "phiE", "phiD")
#: The paper's parameter names (eq. 2-2, 4-4..4-8) for each sensor state's pole.
PARAMETER_TO_SENSOR = {"aN": "nablaN", "aE": "nablaE", "bN": "epsN", "bE": "epsE", "bD": "epsD"}
SENSOR_TO_PARAMETER = {v: k for k, v in PARAMETER_TO_SENSOR.items()}
PARAMETER_NAMES = tuple(PARAMETER_TO_SENSOR)

#: What each state is, with the unit kind ("velocity", "angle", "accel", "rate").
STATE_UNIT_KIND = {
    "uN": "velocity", "vE": "velocity",
    "phiN": "angle", "phiE": "angle", "phiD": "angle",
    "nablaN": "accel", "nablaE": "accel",
    "epsN": "rate", "epsE": "rate", "epsD": "rate",
}
#: What each state is, in words (the paper's eq. 2-1 and 2-2).
STATE_DESCRIPTION = {
    "uN": "north velocity error u_N", "vE": "east velocity error v_E",
    "phiN": "north tilt phi_N", "phiE": "east tilt phi_E", "phiD": "heading error phi_D",
    "nablaN": "north accel. error nabla_N", "nablaE": "east accel. error nabla_E",
    "epsN": "north gyro error eps_N", "epsE": "east gyro error eps_E", "epsD": "down gyro error eps_D",
}


def state_units(names, units: str, *, display: bool = False) -> dict[str, tuple[float, str]]:
    """{state: (factor, label)} for the states of the alignment model among ``names``.

    units : the scenario's length unit ("ft" or "si").  display=False: the model's own units
    (factor 1: length/s, rad, length/s^2, rad/s); display=True: units for plots and tables
    (mrad, 1e-3 length/s^2, deg/h), a value in model units times ``factor`` is in ``label``.
    """
    if units not in LENGTH_UNIT_LABEL:   # a general system (--system): its states carry no alignment units
        return {}
    L = LENGTH_UNIT_LABEL[units]
    kinds = ({"velocity": (1.0, f"{L}/s"), "angle": (1e3, "mrad"), "accel": (1e3, f"1e-3 {L}/s^2"),
              "rate": (180 / np.pi * 3600, "deg/h")} if display else
             {"velocity": (1.0, f"{L}/s"), "angle": (1.0, "rad"), "accel": (1.0, f"{L}/s^2"), "rate": (1.0, "rad/s")})
    return {s: kinds[STATE_UNIT_KIND[s]] for s in names if s in STATE_UNIT_KIND}


def alignment_matrices_exact(
    alphas: Mapping[str, Fraction], omega_n: Fraction, omega_d: Fraction, gravity: Fraction
) -> tuple[list[list[Fraction]], list[list[Fraction]]]:
    """Exact A (10, 10) and C (2, 10) in :data:`STATE_NAMES` order.

    ``alphas`` maps each sensor state to its pole (1/s); the other arguments are the
    Earth-rate components (rad/s) and gravity (length/s^2), all rational.
    """
    idx = {s: i for i, s in enumerate(STATE_NAMES)}
    zero = Fraction(0)
    A = [[zero] * 10 for _ in range(10)]

    def put(row, col, value):
        A[idx[row]][idx[col]] = value

    put("uN", "vE", 2 * omega_d)
    put("uN", "phiE", gravity)
    put("uN", "nablaN", Fraction(1))
    put("vE", "uN", -2 * omega_d)
    put("vE", "phiN", -gravity)
    put("vE", "nablaE", Fraction(1))
    put("phiN", "phiE", omega_d)
    put("phiN", "epsN", Fraction(1))
    put("phiE", "phiN", -omega_d)
    put("phiE", "phiD", omega_n)
    put("phiE", "epsE", Fraction(1))
    put("phiD", "phiE", -omega_n)
    put("phiD", "epsD", Fraction(1))
    for sensor in SENSOR_STATES:
        put(sensor, sensor, alphas[sensor])
    C = [[zero] * 10 for _ in range(2)]
    for row, name in enumerate(MEASUREMENT_NAMES):
        C[row][idx[name]] = Fraction(1)
    return A, C


def _positive_values(table: Mapping[str, float], names, field: str, what: str) -> list[float]:
    """table[name] for each of ``names``, each a finite number > 0, or an error naming the field."""
    out = []
    for name in names:
        if name not in table:
            raise InputError(f"{field}: no value for {what} {name!r}")
        value = table[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 or not np.isfinite(value):
            raise InputError(f"{field}.{name}: {value!r} must be a positive number")
        out.append(float(value))
    return out


def _noise_inputs(sensors: Mapping[str, SensorModel], nav_noise_psd: Mapping[str, float]) -> tuple[list[str], list[float]]:
    """The states a white noise drives, one noise each (the sensor states, then the navigation
    states of ``nav_noise_psd``), and each noise's PSD."""
    for name, value in nav_noise_psd.items():
        if name not in NAVIGATION_STATES:
            raise InputError(f"nav_noise_psd.{name}: not a navigation state {list(NAVIGATION_STATES)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0 or not np.isfinite(value):
            raise InputError(f"nav_noise_psd.{name}: {value!r} must be a finite number >= 0")
    return (list(SENSOR_STATES) + list(nav_noise_psd),
            [sensors[s].q for s in SENSOR_STATES] + [float(nav_noise_psd[s]) for s in nav_noise_psd])


def build_alignment_model(
    sensors: Mapping[str, SensorModel],
    *,
    lat_deg: float,
    gravity: float,
    measurement_noise_psd: Mapping[str, float],
    nav_sigma: Mapping[str, float],
    earth_rate_rad_s: float = EARTH_RATE_RAD_S,
    nav_noise_psd: Mapping[str, float] | None = None,
) -> LinearStochasticSystem:
    """Build the named alignment model.

    Parameters
    ----------
    sensors : {sensor state: SensorModel} for nablaN, nablaE (length/s^2) and epsN,
        epsE, epsD (rad/s).
    lat_deg : latitude L, degrees.
    gravity : g, length/s^2 (32.174 ft/s^2 or 9.80665 m/s^2).
    measurement_noise_psd : {vE, uN: R_ii}, (length/s)^2 s; R is diagonal.
    nav_sigma : {uN, vE, phiN, phiE, phiD: 1 sigma} used as the numerical scale of
        the navigation states (length/s, rad).  Sensor states use their own sigma.
    earth_rate_rad_s : Omega, rad/s.
    nav_noise_psd : {navigation state: PSD} white noise driving a navigation state directly,
        which a real IMU has and the paper's model does not: the velocity random walk on uN,
        vE ((length/s)^2/s) and the angle random walk on phiN, phiE, phiD (rad^2/s).  One
        more noise input per entry.

    Returns
    -------
    LinearStochasticSystem with n = 10, m = 2, p = 5 (one noise per sensor state) plus one
    per ``nav_noise_psd`` entry, and exact rational matrices attached.
    """
    check_latitude(lat_deg)
    missing = [s for s in SENSOR_STATES if s not in sensors]
    if missing:
        raise InputError(f"sensors: no model for {missing}; need all of {list(SENSOR_STATES)}")
    unknown = [s for s in sensors if s not in SENSOR_STATES]
    if unknown:
        raise InputError(f"sensors: unknown sensor state(s) {unknown}; known: {list(SENSOR_STATES)}")
    g_exact = to_fraction(gravity, "gravity")
    if g_exact <= 0:
        raise InputError(f"gravity: {gravity!r} must be > 0")
    omega_n, omega_d = earth_rate_ned_exact(lat_deg, earth_rate_rad_s)
    alphas = {s: sensors[s].alpha_per_s for s in SENSOR_STATES}
    A_exact, C_exact = alignment_matrices_exact(alphas, omega_n, omega_d, g_exact)

    idx = {s: i for i, s in enumerate(STATE_NAMES)}
    driven, q = _noise_inputs(sensors, nav_noise_psd or {})
    p = len(driven)
    G_exact = [[Fraction(0)] * p for _ in range(10)]
    for col, state in enumerate(driven):
        G_exact[idx[state]][col] = Fraction(1)
    Q_exact = [[Fraction(q[i]) if i == j else Fraction(0) for j in range(p)] for i in range(p)]

    R = np.diag(_positive_values(measurement_noise_psd, MEASUREMENT_NAMES, "measurement_noise_psd", "measurement"))
    scale = np.empty(10)
    scale[[idx[name] for name in NAVIGATION_STATES]] = _positive_values(nav_sigma, NAVIGATION_STATES, "nav_sigma",
                                                                         "state")
    for sensor in SENSOR_STATES:
        scale[idx[sensor]] = sensors[sensor].sigma

    to_float = lambda M: np.array([[float(v) for v in row] for row in M])
    return LinearStochasticSystem(
        A=to_float(A_exact),
        G=to_float(G_exact),
        Q=np.diag(q),
        C=to_float(C_exact),
        R=R,
        state_names=STATE_NAMES,
        measurement_names=MEASUREMENT_NAMES,
        noise_names=tuple(f"w_{s}" for s in driven),
        state_scale=scale,
        exact=ExactMatrices(
            A=tuple(map(tuple, A_exact)),
            G=tuple(map(tuple, G_exact)),
            Q=tuple(map(tuple, Q_exact)),
            C=tuple(map(tuple, C_exact)),
        ),
    )
