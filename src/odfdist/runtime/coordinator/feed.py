"""The dashboard's points, at its own rate (every ``dashboard.every`` steps and the last): the
contracted estimate with its actual 1 sigma (roll, pitch and heading first for an IMU run), the
difference from the centralized estimate where that step was compared in the run, and the
innovation.  Present only when a dashboard is (its bands need the covariance beside the run)."""

from __future__ import annotations

import numpy as np


class DashboardFeed:
    """dashboard : dashboard.DashboardState; steps : the StepAssembler; attitude : the
    AttitudeTracker of an IMU run, or None; C_scaled (m, n), S (n,), N (m,): the scaled
    measurement matrix and the states' and measurements' scales."""

    def __init__(self, dashboard, steps, attitude, C_scaled: np.ndarray, S: np.ndarray, N: np.ndarray) -> None:
        self.dashboard, self.steps, self.attitude = dashboard, steps, attitude
        self.C_scaled, self.S, self.N = C_scaled, S, N

    def record(self, k: int) -> None:
        """The point of step k + 1 (step k just completed)."""
        steps = self.steps
        x = steps.contracted_at(k + 1)
        z = steps.records.measured[steps.records.row(k)]
        nu = z / self.N - self.C_scaled @ steps.contracted_at(k)
        reference = steps.reference
        current = steps.reference_step == k + 1 and reference is not None and reference.P is not None
        sigma = np.sqrt(np.clip(np.diag(reference.P), 0, None)) * self.S if current else np.full(len(self.S), np.nan)
        values, sigmas = x * self.S, sigma
        if self.attitude is not None:
            attitude = self.attitude.attitude(k + 1, x, reference.P if current else None)
            values = np.concatenate([attitude.euler_deg if attitude else np.full(3, np.nan), values])
            sigmas = np.concatenate([attitude.sigma_deg if current and attitude else np.full(3, np.nan), sigmas])
        diff = float(np.abs(x - steps.centralized_at(k + 1)).max()) if steps.compared_in_run(k) else float("nan")
        self.dashboard.record_step(k + 1, values, sigmas, diff, nu)
