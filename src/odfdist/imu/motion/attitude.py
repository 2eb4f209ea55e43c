"""Roll, pitch and heading of body-to-NED rotation matrices, and their 1 sigma from an attitude
error covariance, without a scipy Rotation per step."""

from __future__ import annotations

import numpy as np



def euler_deg(C: np.ndarray) -> np.ndarray:
    """(..., 3) roll, pitch, heading (ZYX Euler angles, heading in [0, 360)) of C_nb (..., 3, 3), deg."""
    roll = np.arctan2(C[..., 2, 1], C[..., 2, 2])
    pitch = -np.arcsin(np.clip(C[..., 2, 0], -1.0, 1.0))
    heading = np.arctan2(C[..., 1, 0], C[..., 0, 0])
    return np.stack([np.degrees(roll), np.degrees(pitch), np.degrees(heading) % 360.0], axis=-1)


def euler_jacobian(C: np.ndarray) -> np.ndarray:
    """(..., 3, 3) d(roll, pitch, heading) / d(psi), rad/rad, at C_nb (..., 3, 3), for an attitude
    error psi in NED (C_true = exp([psi x]) C): the inverse of the Euler kinematics' matrix, whose
    columns are the axes the three angles turn about in NED, R_z(yaw) R_y(pitch) e_x, R_z(yaw) e_y
    and e_z (the sign is immaterial to a covariance).  Analytic: a finite difference would carry
    the angles' rounding into the 1 sigma at 1e-9."""
    roll_pitch_yaw = np.radians(euler_deg(C))
    pitch, yaw = roll_pitch_yaw[..., 1], roll_pitch_yaw[..., 2]
    E = np.zeros(C.shape[:-2] + (3, 3))
    E[..., 0, 0], E[..., 1, 0], E[..., 2, 0] = np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), -np.sin(pitch)
    E[..., 0, 1], E[..., 1, 1] = -np.sin(yaw), np.cos(yaw)
    E[..., 2, 2] = 1.0
    return np.linalg.inv(E)


def euler_sigma_deg(C: np.ndarray, P_psi: np.ndarray) -> np.ndarray:
    """(..., 3) 1 sigma of roll, pitch, heading, deg, of attitude error covariances P_psi (..., 3, 3)."""
    J = euler_jacobian(C)
    cov = J @ P_psi @ np.swapaxes(J, -1, -2)
    return np.degrees(np.sqrt(np.maximum(np.diagonal(cov, axis1=-2, axis2=-1), 0.0)))


def wrap_deg(angle_deg):
    """Angles wrapped to [-180, 180) deg."""
    return (np.asarray(angle_deg) + 180.0) % 360.0 - 180.0
