"""A moving-base run's dashboard (``launch --imu IMU --gnss GNSS --dashboard PORT``, recorded or
live): what a driver aligning a vehicle watches as the run goes.

The server is the static run's (:class:`.dashboard.Dashboard`: ``/`` the page, here
``static/motion.html``; ``/events`` server-sent events, 5 per second, with what is new since the
last; ``/state`` the whole state as JSON).  :class:`MotionDashboardState` records the distributed
pass's imu.motion.driver.StepView, one a filter step:

* at every step roll, pitch and heading with their 1 sigma (deg; the page draws BAND_SIGMA-sigma
  bands), the speed over ground of the filter's GNSS-aided velocity (m/s) and the turn rate about
  the vertical (deg/s), the heading hypotheses alive (and every change of their number, exactly);
* at every fix the position's and the velocity's NIS (each chi-square with DOF degrees of
  freedom), their means over DOF in the last WINDOW_S and the bound of such a mean
  (imu.motion.consistency.RunningConsistency, the report's own rule, fed here as the fixes come);
* heading's claim "known to KNOWN_DEG": sigma below it, one hypothesis, the last window
  consistent (the consistency module's rule, step by step), made and withdrawn;
* at the end the report's warnings ({quantity, message}, a parameter written as its flag, as
  launch prints them), claims and consistency, which are the run's word where the running claims
  differ (a fix counts here from the step it is taken at).

The coordinator's loop records (a little arithmetic and a few appends a step, under the lock);
the HTTP threads only read, and no Zenoh call is made from them.  Each series keeps at most
MAX_POINTS: where it would hold more, every other point goes and its stride doubles, and a client
is sent the series whole again (the cursor's ``generation``).
"""

from __future__ import annotations

import math
import threading
import time
from contextlib import contextmanager
from typing import Iterator

from ...imu.motion.consistency import DOF, KNOWN_DEG, WINDOW_S, RunningConsistency
from ..run.events import DashboardEvent, emit
from .dashboard import Dashboard, finite

MAX_POINTS = 1500     # points kept a series (steps, fixes), and changes kept (hypotheses, claims)
BAND_SIGMA = 3.0      # the attitude's bands: this many 1 sigma either side


class Series:
    """Rows of named columns, one kept in ``every`` offered, at most ``max_points``: where full,
    every other row goes and ``every`` doubles; the last row offered and not kept is ``pending``
    (the run's end keeps it: :meth:`flush`)."""

    def __init__(self, names: tuple[str, ...], max_points: int) -> None:
        self.names, self.max_points = names, max_points
        self.columns: dict[str, list] = {n: [] for n in names}
        self.every, self.offered = 1, 0
        self.pending: tuple | None = None

    def __len__(self) -> int:
        return len(self.columns[self.names[0]])

    def offer(self, row: tuple) -> bool:
        """One row (a value a column); True where the series was thinned (its earlier rows changed)."""
        self.offered += 1
        if (self.offered - 1) % self.every:
            self.pending = row
            return False
        self._append(row)
        if len(self) < self.max_points:
            return False
        for n in self.names:
            self.columns[n] = self.columns[n][::2]
        self.every *= 2
        return True

    def flush(self) -> None:
        if self.pending is not None:
            self._append(self.pending)

    def _append(self, row: tuple) -> None:
        self.pending = None
        for n, v in zip(self.names, row):
            self.columns[n].append(v)

    def since(self, k: int) -> dict[str, list]:
        return {n: c[k:] for n, c in self.columns.items()}


class MotionDashboardState:
    """What the page shows (the module docstring); every method takes the lock briefly."""

    PAGE = "motion.html"
    bench_path = None     # the static page's benchmark: none here

    def __init__(self, *, run_id: str, live: bool, grade: str, rate_hz: float, max_points: int = MAX_POINTS) -> None:
        """live: the streams of a live run (else two logs); grade: the IMU grade's name; rate_hz: the
        filter's rate, Hz."""
        self.lock = threading.Lock()
        self.max_points = max_points
        self.meta = {"run_id": run_id, "kind": "motion", "live": live, "grade": grade, "rate_hz": rate_hz,
                     "band_sigma": BAND_SIGMA, "known_deg": KNOWN_DEG, "window_s": WINDOW_S, "dof": DOF,
                     "max_points": max_points,
                     "speed_source": "the filter's velocity, aided by the GNSS velocity (horizontal)"}
        self.steps = Series(("t", "euler_deg", "sigma_deg", "speed_m_s", "turn_rate_deg_s", "components"), max_points)
        self.fixes = Series(("t", "nis_position", "nis_velocity", "position_ratio", "velocity_ratio", "bound"),
                            max_points)
        self.generation = 0
        self.hypotheses: list[list] = []    # [time_s, alive] at the first step and at every change
        self.claims: list[dict] = []        # {from_s, withdrawn_s (None: standing)}, as the run goes
        self.consistency = RunningConsistency()
        self.run = {"phase": "waiting", "time_s": None, "steps": 0, "fixes": 0, "components": None,
                    "euler_deg": None, "sigma_deg": None, "speed_m_s": None, "turn_rate_deg_s": None,
                    "consistent": True, "error": None}
        self.final: dict | None = None

    def on_step(self, view) -> None:
        """imu.motion.driver's on_step: one filter step's StepView."""
        t = float(view.time_s)
        fix_row = None
        if view.fix is not None:
            f = view.fix
            ratios = self.consistency.fix(float(f.time_s), float(f.nis_position), float(f.nis_velocity))
            fix_row = (float(f.time_s), *finite([f.nis_position, f.nis_velocity, *ratios]))
        holds = self.consistency.step(t, float(view.sigma_deg[2]), int(view.components))
        euler, sigma = finite(view.euler_deg), finite(view.sigma_deg)
        speed = float(math.hypot(view.velocity_m_s[0], view.velocity_m_s[1]))
        turn = math.degrees(float(view.turn_rate_rad_s))
        row = (t, euler, sigma, *finite([speed, turn]), int(view.components))
        with self.lock:
            thinned = self.steps.offer(row)
            if fix_row is not None:
                thinned = self.fixes.offer(fix_row) or thinned
                self.run["fixes"] += 1
            if thinned:
                self.generation += 1
            self._changes(t, int(view.components), holds)
            if self.run["phase"] == "waiting":
                self.run["phase"] = "aligning"
            self.run.update(time_s=t, steps=self.run["steps"] + 1, euler_deg=euler, sigma_deg=sigma,
                            speed_m_s=row[3], turn_rate_deg_s=row[4], components=int(view.components),
                            consistent=self.consistency.consistent)

    def _changes(self, time_s: float, components: int, holds: bool) -> None:
        """The hypotheses' count where it changed; the claim made or withdrawn (the lock held)."""
        if not self.hypotheses or self.hypotheses[-1][1] != components:
            self.hypotheses.append([time_s, components])
            del self.hypotheses[:-self.max_points]
        standing = bool(self.claims) and self.claims[-1]["withdrawn_s"] is None
        if holds and not standing:
            self.claims.append({"from_s": time_s, "withdrawn_s": None})
            del self.claims[:-self.max_points]
        elif not holds and standing:
            self.claims[-1]["withdrawn_s"] = time_s

    def set_phase(self, phase: str) -> None:
        with self.lock:
            self.run["phase"] = phase

    def finish(self, report: dict) -> None:
        """The run's report (coordinator.motion's): its warnings, claims and consistency, its error,
        their parameters written as the flags that set them, as launch prints them."""
        # the page is the command line's, as launch's output is: cli.flags is the one place that knows
        # a parameter's flag (it imports nothing of odfdist)
        from ...cli.flags import report_as_flags

        report = report_as_flags({k: report.get(k) for k in ("warnings", "heading_claims", "heading_known_1deg_s",
                                                             "consistency", "roll_deg", "pitch_deg", "heading_deg",
                                                             "sigma_deg", "error")})
        with self.lock:
            self.steps.flush()
            self.fixes.flush()
            self.final = {key: report.get(key) for key in ("heading_claims", "heading_known_1deg_s", "consistency",
                                                           "roll_deg", "pitch_deg", "heading_deg", "sigma_deg")}
            self.final["warnings"] = list(report.get("warnings") or [])
            self.final["error"] = report.get("error")
            self.run["phase"] = "failed" if report.get("error") else "completed"
            self.run["error"] = report.get("error")

    def snapshot(self, since: list | None = None) -> dict:
        """The state, its series from the cursor ``since`` (a snapshot's ``cursor``; None or an
        earlier generation's: whole, ``reset`` true)."""
        with self.lock:
            reset = since is None or since[0] != self.generation
            steps, fixes = (0, 0) if reset else (since[1], since[2])
            return {"meta": self.meta, "run": dict(self.run, updated=time.time()), "reset": reset,
                    "cursor": [self.generation, len(self.steps), len(self.fixes)], "count": len(self.steps),
                    "series": self.steps.since(steps), "fixes": self.fixes.since(fixes),
                    "hypotheses": [list(h) for h in self.hypotheses], "claims": [dict(c) for c in self.claims],
                    "final": self.final}

    def bench(self) -> None:
        return None


class NullBoard:
    """The dashboard interface of a moving-base run without ``--dashboard``: nothing watches the steps."""

    on_step = None

    def set_phase(self, phase: str) -> None:
        pass

    def finish(self, report: dict) -> None:
        pass


NULL_BOARD = NullBoard()


@contextmanager
def serving(options, spec, stop: threading.Event) -> Iterator[MotionDashboardState | NullBoard]:
    """The dashboard of ``spec.dashboard`` (run.spec.DashboardSpec; None: NULL_BOARD) for the body
    of the with: its address emitted (launch prints it), then served --dashboard-hold-s after the
    body ends (``stop``, the service's stop signal, ends the hold early), then closed."""
    if spec.dashboard is None:
        yield NULL_BOARD
        return
    board = spec.dashboard
    state = MotionDashboardState(run_id=options.run_id, live=spec.motion.live is not None, grade=spec.motion.grade,
                                 rate_hz=spec.rate_hz)
    server = Dashboard(state, board.host, board.port)
    emit(DashboardEvent(f"http://{board.host}:{server.port}/"))
    try:
        yield state
        stop.wait(board.hold_s)
    finally:
        server.close()
