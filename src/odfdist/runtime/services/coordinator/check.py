"""How a run is held to the centralized filter, and the check made after the stepping.

The contracted distributed estimate must equal the centralized eq. (3-15) estimator on the same
measurements to rounding (paper, sec. 3).  Where that comparison is made is a choice of the run's
cost, not of its exactness (:class:`CheckKind`):

* ``after`` (``--check every``, the default where nothing needs the covariance as it goes): each
  completed step's z_k and contracted x^_(k+1) are appended to a :class:`CheckLog` (a file of
  float64 rows: bounded memory however long the run), and the centralized trajectory is run over
  them once the stepping is over, so the measured stretch holds only the contraction;
* ``beside`` (``--check every`` in an IMU run or with the dashboard: their 1-sigma bands are the
  actual error covariance of the estimate at each step): the centralized trajectory steps beside
  the run, in the coordinator;
* ``sampled`` (``--check N``): every N-th step, the centralized update from the contracted prior;
* ``off``.
"""

from __future__ import annotations

import enum
import os
import tempfile
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

CHECK_LOG_FILE = "check.f64"   # in --state-dir: a restarted coordinator checks the steps before it too
CHUNK_ROWS = 1024              # rows read back at a time by the after-run check
BLOCK_ROWS = 256               # rows held in memory before they are written


class CheckKind(enum.Enum):
    AFTER = "after"
    BESIDE = "beside"
    SAMPLED = "sampled"
    OFF = "off"

    @classmethod
    def of(cls, check_every: int, covariance_in_run: bool) -> "CheckKind":
        """The kind for ``--check`` (1 every, N > 1, 0 off); covariance_in_run: the run needs the
        estimate's actual error covariance as it goes (an IMU run's attitude, the dashboard)."""
        if check_every == 0:
            return cls.OFF
        if check_every > 1:
            return cls.SAMPLED
        return cls.BESIDE if covariance_in_run else cls.AFTER

    def describe(self, check_every: int) -> str:
        """One sentence for the report: what was compared, and when."""
        return {CheckKind.AFTER: "the centralized filter's whole trajectory, run after the stepping on the "
                                 "recorded measurements and compared with every step's contracted estimate",
                CheckKind.BESIDE: "the centralized filter's whole trajectory, stepped beside the run",
                CheckKind.SAMPLED: "the centralized update from the contracted prior, every "
                                   f"{check_every}th step",
                CheckKind.OFF: "none"}[self]


class CheckLog:
    """Every completed step's scaled z_k (m,) and contracted x^_(k+1) (n,), one float64 row of
    m + n values a step, in a file: ``--state-dir``'s CHECK_LOG_FILE (kept for a restarted
    coordinator) or an anonymous temporary file."""

    def __init__(self, n: int, m: int, state_dir: Path | None = None) -> None:
        self.n, self.m = n, m
        self.row_bytes = 8 * (n + m)
        if state_dir is None:
            self.file = tempfile.TemporaryFile()
        else:
            path = Path(state_dir) / CHECK_LOG_FILE
            self.file = open(path, "r+b" if path.exists() else "w+b")
        self.file.seek(0, os.SEEK_END)
        self.rows = self.written = self.file.tell() // self.row_bytes   # rows appended, rows on disk
        self.block = np.empty((BLOCK_ROWS, n + m))

    def append(self, z_scaled: np.ndarray, x: np.ndarray) -> None:
        """One step's row, held in a block written BLOCK_ROWS at a time (a row copy a step)."""
        row = self.rows - self.written
        self.block[row, :self.m] = z_scaled
        self.block[row, self.m:] = x
        self.rows += 1
        if row + 1 == BLOCK_ROWS:
            self.flush()

    def flush(self) -> None:
        """Every row appended so far on disk (before the coordinator's state names them done)."""
        held = self.rows - self.written
        if held:
            self.file.write(self.block[:held].tobytes())
            self.written = self.rows
        self.file.flush()

    def truncate(self, rows: int) -> bool:
        """Keep the first ``rows`` (a coordinator resumed at step ``rows``); False where fewer are held."""
        self.flush()
        if self.rows < rows:
            return False
        self.file.truncate(rows * self.row_bytes)
        self.file.seek(0, os.SEEK_END)
        self.rows = self.written = rows
        return True

    def chunks(self, rows: int = CHUNK_ROWS) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(z (r, m), x (r, n)) blocks of the rows in order."""
        self.flush()
        self.file.seek(0)
        left = self.rows
        while left > 0:
            take = min(rows, left)
            block = np.frombuffer(self.file.read(take * self.row_bytes), dtype=np.float64).reshape(take, -1)
            yield block[:, :self.m], block[:, self.m:]
            left -= take
        self.file.seek(0, os.SEEK_END)

    def close(self) -> None:
        self.file.close()


def check_after(log: CheckLog, reference, fold: Callable[[np.ndarray, np.ndarray], None]) -> int:
    """Run the centralized estimator (filters.distributed.CentralizedReference, fresh) over the
    logged measurements and hand ``fold`` (steprecords.StepRecords.fold, as the in-run check folds
    a step in) each logged contracted x^_(k+1) with its x^_c,(k+1); returns the steps compared."""
    steps = 0
    for z_block, x_block in log.chunks():
        for z, x in zip(z_block, x_block):
            fold(x, reference.step(z))
            steps += 1
    return steps
