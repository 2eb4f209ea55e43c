"""A live stream's alignment: the model fixed from its coarse window, the mechanization advanced
as samples arrive.

:class:`LiveMechanization` continues :func:`.align.prepare_alignment` (``model_window`` coarse,
``planned_steps``) sample by sample: the same increments (:func:`.strapdown.sample_increments`,
each interval's own), the same step grouping (:func:`.strapdown.combine`) and the same
strapdown equations, so that a stream fed in any chunks gives the very numbers the whole log
gives at once (tested).  :class:`SpoolReader` reads the rows a stream's spool file has gained.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from .align import Prepared, coarse_samples
from .log import ImuLog
from .strapdown import Mechanization, Strapdown, combine, sample_increments

#: the spool's header: a csv log of :mod:`.log` (rates, body FRD, time from the first stamp)
SPOOL_HEADER = "time (s),gyro_x (rad/s),gyro_y (rad/s),gyro_z (rad/s),accel_x (m/s^2),accel_y (m/s^2),accel_z (m/s^2)"


class LiveMechanization:
    """prepared : :func:`.align.prepare_alignment` of the stream's first samples (model_window coarse,
    planned_steps = the run's); ``extend(time_s, gyro, accel)`` adds the samples after the last one
    it holds (body FRD rates: rad/s, m/s^2); ``steps_ready``: measurements z_k available."""

    def __init__(self, prepared: Prepared) -> None:
        log, options = prepared.log, prepared.options
        if options.model_window != "coarse":
            raise InputError("a live stream's model comes from its coarse window (model_window coarse)")
        self.prepared = prepared
        self.planned = prepared.setup.steps
        self.per, n_coarse = coarse_samples(log, options)
        if prepared.inspection.coarse_method(options.coarse) == "inertial":
            n_coarse -= n_coarse % self.per                 # as prepare_alignment: whole steps in the window
        self.period_s = prepared.mechanization.period_s
        # the fine part mechanized again from the coarse attitude, as prepare_alignment's mechanize
        # does (continuing from its stored attitudes would not: they went through Rotation)
        self.nav = Strapdown(prepared.coarse.attitude, self.period_s, prepared.place)
        self.attitudes = [self.nav.attitude]
        self.velocity = [np.zeros(3)]
        self.time_s = list(log.time_s[n_coarse:])
        self.gyro = list(log.gyro[n_coarse:])
        self.accel = list(log.accel[n_coarse:])
        self.sensor_type = log.sensor_type
        self._advance()

    @property
    def steps_ready(self) -> int:
        """How many measurements z_0 .. z_(steps_ready - 1) are known (z_k is the velocity at step k)."""
        return min(len(self.velocity), self.planned)

    @property
    def complete(self) -> bool:
        return len(self.velocity) > self.planned            # the attitude at the last step too

    def attitude(self, k: int) -> Rotation | None:
        """The mechanized C_nb at step k, or None where its samples are not in yet."""
        return Rotation.from_matrix(self.attitudes[k]) if k < len(self.attitudes) else None

    def z(self, k: int) -> np.ndarray:
        """z_k (2,) = the mechanized (vE, uN) at step k, m/s."""
        return self.velocity[k][[1, 0]]

    def extend(self, time_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        self.time_s.extend(time_s)
        self.gyro.extend(gyro)
        self.accel.extend(accel)
        self._advance()

    def _advance(self) -> None:
        """Mechanize every whole step the held samples allow (the step's per + 1 samples: its intervals)."""
        whole = (len(self.time_s) - 1) // self.per
        whole = min(whole, self.planned + 1 - len(self.velocity))
        if whole <= 0:
            return
        used = whole * self.per
        chunk = ImuLog(np.array(self.time_s[:used + 1]), np.array(self.gyro[:used + 1]), np.array(self.accel[:used + 1]),
                       self.sensor_type, "stream", "stream")
        theta, dv, _ = sample_increments(chunk)
        phi, dv_b0 = combine(theta, dv, self.per)
        turns = Rotation.from_rotvec(phi).as_matrix()
        for k in range(whole):
            self.nav.advance(turns[k], dv_b0[k])
            self.attitudes.append(self.nav.attitude)
            self.velocity.append(self.nav.velocity)
        del self.time_s[:used], self.gyro[:used], self.accel[:used]

    def prepared_now(self) -> Prepared:
        """The prepared alignment with the mechanization and the measurements so far."""
        steps = len(self.velocity) - 1
        z = np.array(self.velocity[:min(steps, self.planned)])[:, [1, 0]]
        mech = Mechanization(Rotation.from_matrix(np.array(self.attitudes)), np.array(self.velocity), self.period_s)
        return replace(self.prepared, mechanization=mech, z=z)


class SpoolReader:
    """Reads the rows a spool file (:data:`SPOOL_HEADER`) has gained since the last call."""

    def __init__(self, path: str | Path, skip_rows: int = 0) -> None:
        self.path = Path(path)
        self.offset = 0
        self.rest = b""
        self.skip = skip_rows     # rows already read another way

    def read_new(self) -> np.ndarray:
        """(rows, 7) of the whole lines appended since the last call (the header skipped)."""
        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                data = f.read()
        except OSError as exc:
            raise InputError(f"stream spool {str(self.path)!r}: {exc.strerror}") from None
        self.offset += len(data)
        data = self.rest + data
        cut = data.rfind(b"\n") + 1
        self.rest = data[cut:]
        rows = [line for line in data[:cut].decode("ascii").splitlines() if line and not line.startswith("time")]
        dropped = min(self.skip, len(rows))
        rows, self.skip = rows[dropped:], self.skip - dropped
        if not rows:
            return np.zeros((0, 7))
        return np.array([[float(v) for v in line.split(",")] for line in rows])
