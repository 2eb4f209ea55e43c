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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..model.earth import earth_rate_ned_vector, normal_gravity


def attitude_from_vectors(f_b: np.ndarray, w_b: np.ndarray, lat_deg: float, height_m: float) -> Rotation:
    """C_nb (body FRD -> NED) from mean specific force f_b (m/s^2) and mean rate w_b (rad/s)."""
    f_n = np.array([0.0, 0.0, -normal_gravity(lat_deg, height_m)])
    w_n = earth_rate_ned_vector(lat_deg)
    rotation, _ = Rotation.align_vectors([f_n, w_n], [f_b, w_b], weights=[np.inf, 1.0])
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


@dataclass(frozen=True)
class CoarseAlignment:
    """attitude : C_nb; window_s : the averaging window; J_f (3, 3) rad per m/s^2 and J_w (3, 3)
    rad per rad/s: d(phi) / d(mean specific force), d(phi) / d(mean rate), body axes."""

    attitude: Rotation
    window_s: float
    samples: int
    J_f: np.ndarray
    J_w: np.ndarray

    @property
    def euler_deg(self) -> np.ndarray:
        return euler_deg(self.attitude)

    def error_covariance(self, accel_cov: np.ndarray, gyro_cov: np.ndarray) -> np.ndarray:
        """(3, 3) covariance of phi, rad^2, for mean-sensor-error covariances (3, 3) each."""
        return self.J_f @ accel_cov @ self.J_f.T + self.J_w @ gyro_cov @ self.J_w.T


def coarse_align(f_b: np.ndarray, w_b: np.ndarray, window_s: float, samples: int, lat_deg: float,
                 height_m: float) -> CoarseAlignment:
    """Coarse attitude from the window's mean specific force and rate, with its error Jacobians."""
    if abs(lat_deg) > 89.0:
        raise InputError(f"--lat-deg: {lat_deg:g}: within 1 deg of a pole the Earth rate has no horizontal part "
                         "to find north by")
    attitude = attitude_from_vectors(f_b, w_b, lat_deg, height_m)
    J_f, J_w = np.empty((3, 3)), np.empty((3, 3))
    for J, vec, step, which in ((J_f, f_b, 1e-4, 0), (J_w, w_b, 1e-9, 1)):
        for i in range(3):
            d = np.zeros(3)
            d[i] = step
            args = (f_b + d, w_b) if which == 0 else (f_b, w_b + d)
            plus = attitude_error(attitude_from_vectors(*args, lat_deg, height_m), attitude)
            args = (f_b - d, w_b) if which == 0 else (f_b, w_b - d)
            minus = attitude_error(attitude_from_vectors(*args, lat_deg, height_m), attitude)
            # attitude_error(computed, reference) is phi of computed against the reference: the
            # error a sensor error of +d causes
            J[:, i] = (plus - minus) / (2 * step)
    return CoarseAlignment(attitude, window_s, samples, J_f, J_w)
