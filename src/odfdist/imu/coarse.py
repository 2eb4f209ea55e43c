"""Analytic coarse alignment from the mean specific force and the mean angular rate.

At rest the accelerometers measure f_b = C_bn (0, 0, -g) and the gyros w_b = C_bn w_ie,n
with w_ie,n = (Omega cos L, 0, -Omega sin L) in NED.  The attitude C_nb is the rotation
that maps the mean body vectors onto these two navigation-frame vectors, gravity exactly
and the Earth rate as nearly as the gravity direction allows (Wahba's problem with an
infinitely weighted primary vector: scipy ``Rotation.align_vectors``, the TRIAD solution).
Any heading 0 to 360 deg, either hemisphere, any tilt; the Earth rate's horizontal part must
not vanish (|lat| < 90).

Its errors are linear in the sensor errors to first order: the attitude error phi (the small
rotation with C_computed = (I - [phi x]) C_true, the paper's convention) is
phi = J_f df + J_w dw, with df, dw the mean accelerometer and gyro errors over the window
(the turn-on biases plus the white noise averaged over T: VRW / rt-T, ARW / rt-T).  J is
computed here by differences of the same function, so the expected accuracy and the fine
filter's initial covariance follow from the grade without a separate formula.

On a base that sways (wind, an engine, people boarding) the mean rate is corrupted by the net
sway over the window, far beyond the Earth rate.  The *inertial-frame* coarse alignment
(:func:`inertial_coarse_align`; Qin, Yan et al., "A novel inertial-frame alignment", and PSINS
``aligni0``) follows the sway with the gyros instead: with b0 and n0 the body and NED frames at
the window's start frozen in inertial space,

    C_nb(t) = C_n0^n(t) C_b0^n0 C_b^b0(t),   C_n0^n(t) = exp(-[w_ie x] t),  C_b^b0 from the gyros,

and the specific force integrated in both frames, V_b0(t) = sum C_b^b0 dv and V_n0(t) =
int exp([w_ie x] s) (0, 0, -g) ds, satisfies V_n0 = C_b0^n0 V_b0 at every t, and so do their
integrals S(t) (the velocity-integration form of Wu and Pan, IEEE Trans. Aerosp. Electron.
Syst. 49(2), 2013); gravity's slow turn about the Earth axis gives north.  C_b0^n0 is the Wahba
solution over the S of every step of the window (scipy ``Rotation.align_vectors``), each series
less its best straight line in t (the same linear map on both sides, so the relation holds): that
removes the velocity the sway had at the window's start, unknown, which S would carry as v0 t.
Sway and vibration then leave bounded displacements against g t^2 / 2, so they average out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..model.earth import Place
from .strapdown import chained_turns, detrended


def attitude_from_vectors(f_b: np.ndarray, w_b: np.ndarray, place: Place) -> Rotation:
    """C_nb (body FRD -> NED) from mean specific force f_b (m/s^2) and mean rate w_b (rad/s) at
    ``place``, where they are -g (up) and the Earth rate in NED."""
    rotation, _ = Rotation.align_vectors([-place.gravity_ned_m_s2, place.earth_rate_ned_rad_s], [f_b, w_b],
                                         weights=[np.inf, 1.0])
    return rotation


def attitude_error(computed: Rotation, true: Rotation) -> np.ndarray:
    """phi (3,) rad with C_computed = (I - [phi x]) C_true: the rotation vector of C_true C_computed^T."""
    return (true * computed.inv()).as_rotvec()


def euler_deg(rotation: Rotation) -> np.ndarray:
    """(roll, pitch, heading) deg of a body -> NED rotation (ZYX Euler angles), heading in [0, 360)."""
    yaw, pitch, roll = rotation.as_euler("ZYX", degrees=True)
    return np.array([roll, pitch, yaw % 360.0])


def euler_jacobian(rotation: Rotation, step: float = 1e-7) -> np.ndarray:
    """(3, 3) d(roll, pitch, heading) / d(phi), rad/rad, at ``rotation``: how an attitude error
    phi (as in :func:`attitude_error`, applied as C = exp(-[phi x]) C_true) moves the angles."""
    base = euler_deg(rotation)
    J = np.empty((3, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = step
        moved = euler_deg(Rotation.from_rotvec(-d) * rotation)
        diff = (moved - base + 180.0) % 360.0 - 180.0
        J[:, i] = np.radians(diff) / step
    return J


def inertial_attitude(phi: np.ndarray, dv: np.ndarray, period_s: float, place: Place) -> Rotation:
    """C_nb at the end of the window from its step increments phi, dv (M, 3) (rad, m/s, body at each
    step's start; ``strapdown.combine``) over steps of ``period_s``: the method of the module docstring."""
    m = len(phi)
    bodies = chained_turns(Rotation.from_rotvec(phi).as_matrix())   # C_b^b0 at the start of each step
    v_b0 = np.cumsum(np.einsum("kij,kj->ki", bodies[:-1], dv), axis=0)
    w_ie, f_n = place.earth_rate_ned_rad_s, -place.gravity_ned_m_s2
    mid = (np.arange(m) + 0.5) * period_s
    v_n0 = np.cumsum(Rotation.from_rotvec(np.outer(mid, w_ie)).apply(f_n) * period_s, axis=0)
    # the relation holds for any linear combination of the velocities at the same times: their
    # integrals (positions) reduce the sway's and the vibration's velocity to bounded displacements,
    # and removing each series' best line in t removes the unknown velocity at the window's start
    b0_to_n0, _ = Rotation.align_vectors(detrended(np.cumsum(v_n0, axis=0)), detrended(np.cumsum(v_b0, axis=0)))
    return Rotation.from_rotvec(-w_ie * m * period_s) * b0_to_n0 * Rotation.from_matrix(bodies[-1])


@dataclass(frozen=True)
class CoarseAlignment:
    """attitude : C_nb; window_s : the averaging window; J_f (3, 3) rad per m/s^2 and J_w (3, 3)
    rad per rad/s: d(phi) / d(mean specific force), d(phi) / d(mean rate), body axes."""

    attitude: Rotation
    window_s: float
    samples: int
    J_f: np.ndarray
    J_w: np.ndarray
    method: str = "analytic"
    noise_cov: np.ndarray | None = None     # (3, 3) rad^2: phi's covariance from the white noise, where measured

    @property
    def euler_deg(self) -> np.ndarray:
        return euler_deg(self.attitude)

    def error_covariance(self, accel_cov: np.ndarray, gyro_cov: np.ndarray) -> np.ndarray:
        """(3, 3) covariance of phi, rad^2, for mean-sensor-error covariances (3, 3) each."""
        return self.J_f @ accel_cov @ self.J_f.T + self.J_w @ gyro_cov @ self.J_w.T


def coarse_align(f_b: np.ndarray, w_b: np.ndarray, window_s: float, samples: int, place: Place) -> CoarseAlignment:
    """Coarse attitude from the window's mean specific force and rate, with its error Jacobians."""
    if abs(place.lat_deg) > 89.0:
        raise InputError(f"`lat_deg`: {place.lat_deg:g}: within 1 deg of a pole the Earth rate has no horizontal part "
                         "to find north by")
    attitude = attitude_from_vectors(f_b, w_b, place)
    J_f, J_w = np.empty((3, 3)), np.empty((3, 3))
    for J, vec, step, which in ((J_f, f_b, 1e-4, 0), (J_w, w_b, 1e-9, 1)):
        for i in range(3):
            d = np.zeros(3)
            d[i] = step
            args = (f_b + d, w_b) if which == 0 else (f_b, w_b + d)
            plus = attitude_error(attitude_from_vectors(*args, place), attitude)
            args = (f_b - d, w_b) if which == 0 else (f_b, w_b - d)
            minus = attitude_error(attitude_from_vectors(*args, place), attitude)
            # attitude_error(computed, reference) is phi of computed against the reference: the
            # error a sensor error of +d causes
            J[:, i] = (plus - minus) / (2 * step)
    return CoarseAlignment(attitude, window_s, samples, J_f, J_w)


def inertial_coarse_align(phi: np.ndarray, dv: np.ndarray, period_s: float, place: Place, gyro_noise_rad: float,
                          accel_noise_m_s: float, velocity_wander_m_s: float = 0.0,
                          draws: int = 128) -> CoarseAlignment:
    """The inertial-frame coarse alignment (module docstring) with its error model.

    phi, dv (M, 3): the window's step increments; gyro_noise_rad, accel_noise_m_s: 1 sigma of one
    step's angle and velocity increment from the sensors' white noise (ARW rt-T, VRW rt-T);
    velocity_wander_m_s: the rms of the velocity the base's disturbance adds and takes back (sway
    at a lever arm, vibration), m/s.  J_f, J_w by central differences of the same function for
    constant biases (as mean-rate errors, rad per m/s^2 and rad per rad/s); the noise's and the
    disturbance's share of phi's covariance by ``draws`` seeded draws of both through the same
    function (their sample covariance; the disturbance as a white velocity, whose increments are
    its differences).
    """
    if abs(place.lat_deg) > 89.0:
        raise InputError(f"`lat_deg`: {place.lat_deg:g}: within 1 deg of a pole the Earth rate has no horizontal part "
                         "to find north by")
    args = (period_s, place)
    attitude = inertial_attitude(phi, dv, *args)
    J_f, J_w = np.empty((3, 3)), np.empty((3, 3))
    for J, step, gyro in ((J_f, 1e-4, False), (J_w, 1e-9, True)):
        for i in range(3):
            d = np.zeros(3)
            d[i] = step * period_s
            errors = []
            for sign in (1.0, -1.0):
                moved = (phi + sign * d, dv) if gyro else (phi, dv + sign * d)
                errors.append(attitude_error(inertial_attitude(*moved, *args), attitude))
            J[:, i] = (errors[0] - errors[1]) / (2 * step)
    rng = np.random.default_rng(0)   # fixed: the same log gets the same expected accuracy
    samples = np.empty((draws, 3))
    for j in range(draws):
        wander = velocity_wander_m_s * rng.standard_normal((len(dv) + 1, 3))
        noisy = (phi + gyro_noise_rad * rng.standard_normal(phi.shape),
                 dv + accel_noise_m_s * rng.standard_normal(dv.shape) + np.diff(wander, axis=0))
        samples[j] = attitude_error(inertial_attitude(*noisy, *args), attitude)
    noise_cov = samples.T @ samples / draws
    return CoarseAlignment(attitude, len(phi) * period_s, len(phi), J_f, J_w, "inertial", noise_cov)
