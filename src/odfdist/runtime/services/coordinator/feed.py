"""What follows a step's acknowledgement, off the step's path (:class:`AfterAck`), and the
dashboard's points among it, at its own rate (every ``dashboard.every`` steps and the last): the
contracted estimate with its actual 1 sigma (roll, pitch and heading first for an IMU run), the
difference from the centralized estimate where that step was compared in the run, and the
innovation.  Present only when a dashboard is (its bands need the covariance beside the run)."""

from __future__ import annotations

import numpy as np

from ...run.events import LatencyEvent, emit


class DashboardFeed:
    """dashboard : dashboard.DashboardState; steps : the StepAssembler; attitude : the
    AttitudeTracker of an IMU run, or None; C_scaled (m, n), S (n,), N (m,): the scaled
    measurement matrix and the states' and measurements' scales."""

    def __init__(self, dashboard, steps, attitude, C_scaled: np.ndarray, S: np.ndarray, N: np.ndarray) -> None:
        self.dashboard, self.steps, self.attitude = dashboard, steps, attitude
        self.C_scaled, self.S, self.N = C_scaled, S, N

    def estimate_taken(self, sender: str, step: int, t_ns: int) -> None:
        """A subsystem's estimate of ``step`` (its x^ at step, sent at ``t_ns``) was taken: its step and
        latency from the measurement's stamp on the dashboard."""
        rec = self.steps.pending.get(step - 1)
        latency = (t_ns - rec.t_measurement_ns) / 1e6 if rec is not None and rec.t_measurement_ns else None
        self.dashboard.subsystem(sender, step=step, latency_ms=latency)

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


class AfterAck:
    """After the coordinator acknowledged completed steps: the dashboard's points (``feed``, every
    ``dashboard_every`` steps and the last), a latency event every ``latency_window`` steps (0: none;
    what a soak reads, runtime.run.events) and the attitude of the last step (``attitude``, an IMU run's
    AttitudeTracker, which publishes it at most every 0.1 s)."""

    def __init__(self, steps, feed: DashboardFeed | None, attitude, dashboard_every: int, latency_window: int,
                 steps_planned: int) -> None:
        self.steps, self.feed, self.attitude = steps, feed, attitude
        self.dashboard_every, self.latency_window, self.steps_planned = dashboard_every, latency_window, steps_planned

    def completed(self, completed: list[int]) -> None:
        for k in completed:
            if self.feed is not None and ((k + 1) % self.dashboard_every == 0 or k + 1 == self.steps_planned):
                self.feed.record(k)
            if self.latency_window and (k + 1) % self.latency_window == 0:
                w = self.steps.records.window_summary()
                emit(LatencyEvent(k + 1 - self.latency_window, k + 1, w["median"], w["p99"], w["max"]))
        if self.attitude is not None:
            self.attitude.completed(completed[-1], self.steps.contracted_at(completed[-1] + 1))
