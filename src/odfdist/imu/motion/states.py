"""The in-motion filter's error states: their names, order and slices.

Each state is the estimate's error (the estimate minus the truth; the attitude's, the rotation
that takes the estimate to the truth, in the body's own axes):

=========  ====  ===========================================================================
block      size  meaning (units)
=========  ====  ===========================================================================
``th``     3     attitude error, body FRD, rad: C_true = C_nb exp([th x])
``dv``     3     velocity error, NED, m/s
``dp``     3     position error north, east, down, m
``bg``     3     gyro bias error, body FRD, rad/s
``ba``     3     accelerometer bias error, body FRD, m/s^2
``sg``     3     gyro scale factor error, body FRD, dimensionless (1e-6 = 1 ppm)
``sa``     3     accelerometer scale factor error, body FRD, dimensionless
``tau``    1     the GNSS time tags' latency error, s (a tag tau late: the fix was taken tau earlier)
``dl``     3     the GNSS antenna's lever arm error, body FRD, m: a *consider* state (below)
=========  ====  ===========================================================================

The attitude error is the body's (C_true = C_nb exp([th x]), Sola's local error; Groves' psi,
in NED, is C_nb th): a gyro bias then turns the attitude by itself, d th/dt = db_g, and an
accelerometer bias and a tilt error reach the velocity together, C_nb (f_b x th - db_a), so the
pair that no drive without turns can tell apart stays so whatever the estimated attitude does.
With the attitude error in NED the filter's own corrections of the attitude turn C_nb in the
bias terms and give it information on that pair that the drive does not (on a straight drive a
consumer IMU's roll 5 to 7 sigma off).

The GNSS antenna's lever arm, given (to its stated 1 sigma) or not (zero, to a metre), is a
*consider* state (Schmidt, "Application of state-space methods to navigation problems", 1966;
Bierman, *Factorization Methods for Discrete Sequential Estimation*, 1977, ch. VIII): its error is
carried in the covariance, with its correlations, and enters every fix, but it is never estimated
(its rows of every gain are zero, :data:`CONSIDER`), so the covariance stays the actual one for a
constant error common to all fixes.  Estimated, it would be unobservable on a drive that does not
turn and linearized on an attitude estimate that drifts: the projection of its error into position
turns with the estimate, not with the vehicle, and gives the filter heading it does not have
(straight MEMS drives 2 to 4 sigma off); left out, as white noise on each fix, it averages down
over the fixes, and an antenna 1.6 m from the IMU, not given, put roll and pitch 3 to 4 sigma
off.

The sensors are modelled as w_meas = (I + diag(s_g)) w + b_g + n_g and f_meas = (I + diag(s_a)) f
+ b_a + n_a (body FRD); the estimates of b and s are taken off the readings
(:mod:`.navigation`).
"""

from __future__ import annotations

import numpy as np

BLOCKS = (("th", "xyz"), ("dv", "ned"), ("dp", "ned"), ("bg", "xyz"), ("ba", "xyz"), ("sg", "xyz"),
          ("sa", "xyz"), ("tau", ""), ("dl", "xyz"))


def _names() -> tuple[str, ...]:
    out = []
    for block, axes in BLOCKS:
        out.extend(f"{block}_{a}" for a in axes) if axes else out.append(block)
    return tuple(out)


STATE_NAMES = _names()
STATES = len(STATE_NAMES)
TH, DV, DP, BG, BA, SG, SA = (slice(3 * i, 3 * i + 3) for i in range(7))
TAU = 21
DL = slice(22, 25)
#: the consider states: carried in the covariance, never estimated (every gain's rows zero)
CONSIDER = tuple(range(DL.start, DL.stop))
MEASUREMENT_NAMES = ("p_n", "p_e", "p_d", "v_n", "v_e", "v_d")
POS, VEL = slice(0, 3), slice(3, 6)


def block_names(*blocks: str) -> tuple[str, ...]:
    """The state names of the blocks given, in the state order."""
    return tuple(n for n in STATE_NAMES if n.split("_")[0] in blocks)


def consider_mask(names) -> np.ndarray:
    """(len(names),) bool: which of the states named are consider states."""
    consider = {STATE_NAMES[i] for i in CONSIDER}
    return np.array([n in consider for n in names], dtype=bool)
