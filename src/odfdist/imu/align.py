"""Stationary alignment of a real IMU: the log inspected (its noise by the Allan deviation, its
disturbance, its physics against the options: :func:`inspect_log`), coarse alignment,
mechanization, and fine alignment by the ODF, the full Kalman filter, the ordinary decomposed
filter or the federated filter; a sensor that cannot find north is levelled instead
(:func:`level_alignment`).

One module a stage, this one their front: :mod:`.options` (the options and shared constants),
:mod:`.inspect` (the log inspected, the grade it shows, the still span of a log that moves),
:mod:`.prepare` (coarse alignment, mechanization, the model), :mod:`.fine` (the filters run and
the attitude from their estimates), :mod:`.level` (a sensor that only levels) and :mod:`.report`
(the JSON report).

Fine alignment is *feed-forward*: the strapdown mechanization (:mod:`.strapdown`) runs
uncorrected from the coarse attitude, and its horizontal velocity is the measurement (the
vehicle stands still, so the mechanized velocity is the velocity error).  The filter
estimates the errors of the paper's model (eq. 2-1 and 2-2), in SI and in NED:

    x = (vE, phiN, epsN, nablaE, uN, phiE, phiD, epsD, epsE, nablaN)

with phi the attitude error (C_mechanized = (I - [phi x]) C_true), nabla the accelerometer
bias and eps the gyro error as the paper's model writes them (phi_dot = -w_ie x phi + eps:
eps is minus the gyro drift in NED, which is how it is reported), and white noise added
that a real IMU has and the paper's model does not: the angle random walk on phi and the
velocity random walk on (uN, vE).  The final attitude is the mechanized one corrected by the
estimated phi.  Feed-forward keeps the measurement stream independent of the filter (so the
distributed runtime can replay it) and is exact as long as the attitude errors stay small
angles, which a coarse alignment of a few degrees or less gives; the closed loop
(:func:`run_filter` with ``loop="closed"``) resets the estimated errors into the mechanization
every step, with the same estimation error and actual covariance.

The filter's initial covariance is the coarse alignment's actual error covariance, jointly
with the biases (the coarse tilt error *is* the horizontal accelerometer bias over g, the
coarse heading error mostly the east gyro bias over Omega cos L): from the coarse
alignment's Jacobians and the grade (:mod:`.coarse`).  The 1 sigma reported is the actual
error covariance of the filter used (its gains applied to the true model,
:func:`odfdist.filters.discrete.actual_covariance`), never a decomposed filter's own.
"""

from __future__ import annotations

from .options import (
    ACCEL,
    ATTITUDE,
    AUTO_LATITUDE_SIGMA_DEG,
    COARSE_METHODS,
    DEG,
    DEG_H,
    FILTERS,
    GAINS,
    GYRO,
    LOOPS,
    MODEL_WINDOWS,
    NOISE_SOURCES,
    NOISE_UNITS,
    NOISIER_FACTOR,
    SMALL_ANGLE_LIMIT_DEG,
    UG,
    VELOCITY,
    AlignmentOptions,
    coarse_samples,
    model_part,
)
from .inspect import (
    MIN_BIAS_SPAN_S,
    Inspection,
    StillChoice,
    inspect_log,
    inspect_still,
    measured_grade,
    refuse_level_only,
    still_part,
)
from .prepare import (
    Prepared,
    alignment_scenario,
    initial_covariance,
    prepare_alignment,
)
from .fine import (
    AlignmentResult,
    Attitude,
    FilterRun,
    angle_error_deg,
    attitude_at,
    attitude_from_estimate,
    biases,
    build_filter,
    corrected_attitude,
    kalman_on,
    nis_summary,
    run_filter,
    static_limits_deg,
    summarize,
)
from .level import (
    LevelAlignment,
    level_alignment,
    level_angles_deg,
)
from .report import (
    context_fields,
    estimate_fields,
    inspection_fields,
    log_fields,
    noise_fields,
    truth_error_fields,
)

__all__ = [
    "ACCEL", "ATTITUDE", "AUTO_LATITUDE_SIGMA_DEG", "AlignmentOptions", "AlignmentResult", "Attitude",
    "COARSE_METHODS", "DEG", "DEG_H", "FILTERS", "FilterRun", "GAINS", "GYRO", "Inspection", "LOOPS",
    "LevelAlignment", "MIN_BIAS_SPAN_S", "MODEL_WINDOWS", "NOISE_SOURCES", "NOISE_UNITS", "NOISIER_FACTOR",
    "Prepared", "SMALL_ANGLE_LIMIT_DEG", "StillChoice", "UG", "VELOCITY", "alignment_scenario",
    "angle_error_deg", "attitude_at", "attitude_from_estimate", "biases", "build_filter", "coarse_samples",
    "context_fields", "corrected_attitude", "estimate_fields", "initial_covariance", "inspect_log",
    "inspect_still", "inspection_fields", "kalman_on", "level_alignment", "level_angles_deg", "log_fields",
    "measured_grade", "model_part", "nis_summary", "prepare_alignment", "noise_fields", "refuse_level_only",
    "run_filter", "static_limits_deg", "still_part", "summarize", "truth_error_fields",
]
