"""The distributed form of eq. (3-15): what each subsystem filter computes every step.

The estimator x^_(k+1) = Phi x^_k + B K_E nu_k (B = M for the fixed-gain filter, B = Phi
for the time-varying one; see :mod:`.discrete`) is row-partitioned over the subsystems
of an overlapping decomposition.  Subsystem i holds x^[S_i] and, every step:

1. forms its innovation nu~_i = z[M_i] - C~_i x^[S_i] from its own measurements;
2. applies its own gain, c_i = V_i K~_i nu~_i (V_i: a state held by k subsystems gets
   1/k of each one's correction; the *overlap correction* for the shared states);
3. sends every other subsystem j its *contribution*, the sum of
   * the off-diagonal *compensation* Phi[S_j, T_ij] x^[T_ij], where T_ij are the states
     i is the canonical holder of (the lowest-numbered subsystem holding them) that j
     does not hold, and
   * the *correction* B[S_j, S_i] c_i;
4. advances x^[S_i] <- Phi[S_i, S_i] x^[S_i] + B[S_i, S_i] c_i + sum_j contribution_ji.

Every block is fixed per run, so each subsystem stacks them once: all its outgoing
contributions are one product ``send_matrix @ [x^[S_i]; c_i]`` (a slice per receiver) and its
own part of the next states another, ``advance_matrix @ [x^[S_i]; c_i]``.

Summed over the subsystems this is exactly the centralized update (each row of Phi x^
and of B K_E nu is split into the parts each holder computes), so the contracted
distributed estimate V x~ equals the centralized one up to rounding; the copies of a
shared state in different subsystems are equal up to rounding too.

Pure numerics: the runtime moves the vectors, this module computes them.  All
quantities are in the scaled coordinates of the system (x_s = S^-1 x, z_s = N^-1 z).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..decomposition.overlapping import OverlappingDecomposition, decompose
from ..errors import InputError
from ..model.discretize import DiscreteModel, discretize, discretize_transition
from ..model.system import LinearStochasticSystem
from .discrete import SubsystemKalman
from .gains import solve_or_explain

MODES = ("fixed", "time-varying")


def check_mode(mode: str) -> str:
    if mode not in MODES:
        raise InputError(f"mode: {mode!r} is not one of {list(MODES)}")
    return mode


@dataclass
class Outbound:
    """What subsystem i sends subsystem j every step: contribution = Phi_comp x^[S_i][comp_src] + B_corr c_i."""

    to: int
    comp_src: np.ndarray        # positions in S_i of T_ij
    Phi_comp: np.ndarray        # Phi[S_j, T_ij], (n_j, |T_ij|)
    B_corr: np.ndarray          # B[S_j, S_i], (n_j, n_i)

    def stacked(self, n_i: int) -> np.ndarray:
        """[Phi_comp on the columns comp_src | B_corr], (n_j, 2 n_i): contribution = stacked @ [x; c]."""
        out = np.zeros((self.B_corr.shape[0], 2 * n_i))
        out[:, self.comp_src] = self.Phi_comp
        out[:, n_i:] = self.B_corr
        return out


@dataclass
class SubsystemFilter:
    """One subsystem's share of the distributed estimator (scaled coordinates).

    index is 0-based.  ``x`` is x^[S_i] at the current step, (n_i,).
    """

    index: int
    mode: str
    state_idx: np.ndarray       # S_i in the full system
    meas_idx: np.ndarray        # M_i
    C_local: np.ndarray         # C[M_i, S_i]
    Phi_local: np.ndarray       # Phi[S_i, S_i]
    B_local: np.ndarray         # B[S_i, S_i]
    inv_multiplicity: np.ndarray  # (n_i,) 1 / (number of subsystems holding each state)
    outbound: list[Outbound]
    inbound_from: list[int]     # the subsystems that send to this one
    K_fixed: np.ndarray | None  # scaled continuous gain K~_i (fixed mode)
    kalman: SubsystemKalman | None  # own covariance recursion (time-varying mode)
    x: np.ndarray = field(default=None)
    _gain: np.ndarray | None = field(default=None, repr=False)
    send_matrix: np.ndarray = field(init=False, repr=False)     # (sum n_j, 2 n_i), every Outbound stacked
    send_slices: list[tuple[int, slice]] = field(init=False, repr=False)   # (j, its rows of send_matrix)
    advance_matrix: np.ndarray = field(init=False, repr=False)  # [Phi_local | B_local], (n_i, 2 n_i)

    def __post_init__(self) -> None:
        n_i = self.n_states
        blocks = [o.stacked(n_i) for o in self.outbound]
        self.send_matrix = np.vstack(blocks) if blocks else np.zeros((0, 2 * n_i))
        ends = np.cumsum([b.shape[0] for b in blocks]).tolist()
        self.send_slices = [(o.to, slice(end - b.shape[0], end)) for o, b, end in zip(self.outbound, blocks, ends)]
        self.advance_matrix = np.hstack([self.Phi_local, self.B_local])

    @property
    def n_states(self) -> int:
        return len(self.state_idx)

    def innovation(self, z_scaled: np.ndarray) -> np.ndarray:
        """nu~_i = z[M_i] - C~_i x^[S_i], (m_i,)."""
        return z_scaled[self.meas_idx] - self.C_local @ self.x

    def current_gain(self) -> np.ndarray:
        """K~_i for this step: the fixed gain, or the time-varying one of the current covariance."""
        if self.mode == "fixed":
            return self.K_fixed
        if self._gain is None:
            self._gain = self.kalman.gain()
        return self._gain

    def correction(self, nu: np.ndarray) -> np.ndarray:
        """c_i = V_i K~_i nu~_i, (n_i,)."""
        return (self.current_gain() @ nu) * self.inv_multiplicity

    def set_gain(self, K: np.ndarray) -> None:
        """Fixed mode: the subsystem's steady-state gain K~_i, (n_i, m_i) scaled."""
        if K.shape != (self.n_states, len(self.meas_idx)):
            raise InputError(f"gain: shape {K.shape}, expected ({self.n_states}, {len(self.meas_idx)})")
        self.K_fixed = K

    def restore(self, x: np.ndarray, P: np.ndarray | None) -> None:
        """Resume from a checkpoint: x^[S_i] and, in time-varying mode, the prior covariance."""
        if x.shape != (self.n_states,):
            raise InputError(f"checkpoint x: shape {x.shape}, expected ({self.n_states},)")
        self.x = np.array(x, dtype=float)
        if self.mode == "time-varying":
            if P is None or P.shape != (self.n_states, self.n_states):
                raise InputError(f"checkpoint P: shape {None if P is None else P.shape}, expected "
                                 f"({self.n_states}, {self.n_states})")
            self.kalman.P = np.array(P, dtype=float)
            self._gain = None

    def after_send(self) -> None:
        """Off the critical path, once this step's messages are out: in time-varying mode,
        advance the covariance with this step's gain and prepare the next step's gain."""
        if self.mode == "fixed":
            return
        self.kalman.advance(self.current_gain())
        self._gain = self.kalman.gain()

    def stacked(self, c: np.ndarray) -> np.ndarray:
        """[x^[S_i]; c_i], (2 n_i,): what both products of a step multiply."""
        return np.concatenate((self.x, c))

    def sent(self, xc: np.ndarray) -> np.ndarray:
        """Every contribution this subsystem sends, stacked in ``outbound`` order, (sum n_j,):
        send_matrix [x; c], ``xc`` from :meth:`stacked`."""
        return self.send_matrix @ xc

    def contributions(self, sent: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """[(j, contribution_ij)] for every subsystem j this one sends to, views of :meth:`sent`."""
        return [(j, sent[rows]) for j, rows in self.send_slices]

    def messages(self, xc: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """[(j, contribution_ij)] for every subsystem j this one sends to; ``xc`` from :meth:`stacked`."""
        return self.contributions(self.sent(xc))

    def own_advance(self, xc: np.ndarray) -> np.ndarray:
        """[Phi_local | B_local] [x; c], (n_i,): x^[S_i] at the next step before its neighbours'
        contributions are added."""
        return self.advance_matrix @ xc

    def finish(self, own: np.ndarray, received: Sequence[np.ndarray]) -> np.ndarray:
        """x^[S_i] at the next step: ``own`` (:meth:`own_advance`, left unchanged) plus every inbound
        contribution, in the order given (NextStates.assemble adds them in the same order)."""
        x = own.copy()
        for contribution in received:
            x += contribution
        self.x = x
        return x

    def advance(self, xc: np.ndarray, received: Sequence[np.ndarray]) -> np.ndarray:
        """x^[S_i] at the next step from [x; c] (:meth:`stacked`) and every inbound contribution."""
        return self.finish(self.own_advance(xc), received)

    def whole_step(self, z_scaled: np.ndarray, received: Sequence[np.ndarray]) -> np.ndarray:
        """One step's whole arithmetic with the inbound contributions given (what a service does
        around its messages; for timing it): correction, contributions, advance and, in
        time-varying mode, the covariance step.  Returns x^[S_i] at the next step."""
        xc = self.stacked(self.correction(self.innovation(z_scaled)))
        self.messages(xc)
        own = self.own_advance(xc)
        self.after_send()
        return self.finish(own, received)


@dataclass(frozen=True)
class NextStates:
    """Every subsystem's next states from what each publishes right after its correction: its own
    advance (:meth:`SubsystemFilter.own_advance`) and the contributions it sent
    (:meth:`SubsystemFilter.sent`).  x^[S_i]_(k+1) = own_i + the contributions sent to i, taken from
    each sender's stacked vector in ascending sender order, the order a subsystem adds what it
    receives: the coordinator's result is the subsystems' own, bit for bit, without waiting for
    their exchange (which then leaves the latency's critical path)."""

    inbound: tuple[tuple[tuple[int, slice], ...], ...]   # receiver i (0-based): (sender j, its rows of j's sent)
    sent_sizes: tuple[int, ...]                           # sum n_j of each sender's sent vector

    @classmethod
    def of(cls, subsystems: Sequence[SubsystemFilter]) -> "NextStates":
        rows: list[list[tuple[int, slice]]] = [[] for _ in subsystems]
        for f in subsystems:
            for j, where in f.send_slices:
                rows[j].append((f.index, where))
        return cls(tuple(tuple(sorted(r, key=lambda t: t[0])) for r in rows),
                   tuple(f.send_matrix.shape[0] for f in subsystems))

    def assemble(self, own: Sequence[np.ndarray], sent: Sequence[np.ndarray]) -> list[np.ndarray]:
        """[x^[S_i]_(k+1) for each i], each (n_i,), from every subsystem's own advance and sent vector."""
        out = []
        for i, senders in enumerate(self.inbound):
            x = own[i].copy()
            for j, where in senders:
                x += sent[j][where]
            out.append(x)
        return out


@dataclass(frozen=True)
class Contraction:
    """x^ = V x~ by V's nonzeros alone (paper eq. 3-15's contraction; V (n, n~) from the
    decomposition): row t of V sums ``weights * x~[columns]`` over its segment, one ``reduceat``
    (a state held by k subsystems: the mean of its k copies).  Every row of a contraction has a
    nonzero (each state is held), so no segment is empty."""

    columns: np.ndarray   # (nnz,) column of each nonzero, row by row
    weights: np.ndarray   # (nnz,) its value
    starts: np.ndarray    # (n,) where each row's nonzeros begin

    @classmethod
    def of(cls, V: np.ndarray) -> "Contraction":
        rows, columns = np.nonzero(V)
        if len(np.unique(rows)) != V.shape[0]:
            raise InputError("contraction: a row of V without a nonzero (a state no subsystem holds)")
        starts = np.searchsorted(rows, np.arange(V.shape[0]))
        return cls(columns, V[rows, columns], starts)

    def __call__(self, x_tilde: np.ndarray) -> np.ndarray:
        """x^ (n,) from x~ (n~,)."""
        return np.add.reduceat(self.weights * x_tilde[self.columns], self.starts)


@dataclass
class DistributedPlan:
    """The whole row-partitioned estimator: the subsystem filters and the centralized reference."""

    system: LinearStochasticSystem      # scaled system
    decomposition: OverlappingDecomposition
    model: DiscreteModel
    mode: str
    B: np.ndarray                       # M (fixed) or Phi (time-varying)
    subsystems: list[SubsystemFilter]
    gain_time_s: list[float]

    def contract(self, local_estimates: Sequence[np.ndarray]) -> np.ndarray:
        """x^ = V x~ from the subsystems' local estimates, (n,)."""
        return self.decomposition.V @ np.concatenate(local_estimates)


def canonical_holders(dec: OverlappingDecomposition) -> np.ndarray:
    """(n,) for each state the lowest-numbered subsystem holding it (0-based)."""
    holder = np.full(dec.system.n_states, -1)
    for sub in reversed(dec.subsystems):
        holder[list(sub.state_idx)] = sub.index
    return holder


#: a message block whose every entry is below this fraction of its matrix's largest entry adds
#: less than rounding to what it is summed into (the states are O(1) in scaled coordinates), so
#: it is not sent: a chain's subsystems then talk to their neighbours only (its Phi falls off
#: as 1e-91 two subsystems away); the coordinator's check compares with the full Phi
NEGLIGIBLE = 1e-18


def _outbound(dec: OverlappingDecomposition, holder: np.ndarray, model: DiscreteModel, B: np.ndarray,
              i: int, j: int) -> Outbound | None:
    """What subsystem i sends subsystem j every step, or None when both blocks are negligible."""
    sub, other = dec.subsystems[i], dec.subsystems[j]
    S_i, S_j = np.array(sub.state_idx), np.array(other.state_idx)
    in_j = set(other.state_idx)
    src = np.array([a for a, t in enumerate(sub.state_idx) if holder[t] == i and t not in in_j], dtype=int)
    Phi_comp = model.Phi[np.ix_(S_j, S_i[src])] if src.size else np.zeros((len(S_j), 0))
    B_corr = B[np.ix_(S_j, S_i)]
    phi_floor = NEGLIGIBLE * np.abs(model.Phi).max()
    b_floor = NEGLIGIBLE * np.abs(B).max()
    if (Phi_comp.size == 0 or np.abs(Phi_comp).max() <= phi_floor) and np.abs(B_corr).max() <= b_floor:
        return None
    return Outbound(to=j, comp_src=src, Phi_comp=Phi_comp, B_corr=B_corr)


def own_kalman(model_i: LinearStochasticSystem, dt_s: float, P0_i: np.ndarray) -> SubsystemKalman:
    """Subsystem i's own covariance recursion (time-varying mode): its model A~_ii, W~_i, C~_i, R~_i
    discretized at dt_s, from its prior covariance P0_i (n_i, n_i)."""
    dm = discretize(model_i.A, model_i.W, model_i.C, model_i.R, dt_s)
    return SubsystemKalman(dm, np.array(P0_i, dtype=float))


def exchange_pairs(plan_parts: dict) -> set[tuple[int, int]]:
    """The (i, j) (0-based) where subsystem i sends subsystem j a contribution each step."""
    dec: OverlappingDecomposition = plan_parts["decomposition"]
    holder = canonical_holders(dec)
    return {(a.index, b.index) for a in dec.subsystems for b in dec.subsystems if a.index != b.index and
            _outbound(dec, holder, plan_parts["model"], plan_parts["B"], a.index, b.index) is not None}


def build_subsystem(plan_parts: dict, i: int, P0: np.ndarray | None) -> SubsystemFilter:
    """Subsystem i's filter from the shared parts (decomposition, model, B, mode).

    In fixed mode without a solved gain in ``plan_parts`` (a subsystem service solves its own
    when the coordinator asks) ``K_fixed`` stays None until :meth:`SubsystemFilter.set_gain`.
    """
    dec: OverlappingDecomposition = plan_parts["decomposition"]
    model: DiscreteModel = plan_parts["model"]
    B: np.ndarray = plan_parts["B"]
    mode: str = plan_parts["mode"]
    holder = canonical_holders(dec)
    sub = dec.subsystems[i]
    S_i = np.array(sub.state_idx)
    outbound = []
    inbound = []
    for other in dec.subsystems:
        if other.index == i:
            continue
        out = _outbound(dec, holder, model, B, i, other.index)
        if out is not None:
            outbound.append(out)
        if _outbound(dec, holder, model, B, other.index, i) is not None:
            inbound.append(other.index)
    K_fixed = kalman = None
    if mode == "fixed":
        K_fixed = plan_parts["gains"].get(i)
    else:
        kalman = own_kalman(dec.subsystem_model(i), model.dt_s, P0[np.ix_(S_i, S_i)])
    return SubsystemFilter(
        index=i, mode=mode, state_idx=S_i, meas_idx=np.array(sub.measurement_idx),
        C_local=model.C[np.ix_(list(sub.measurement_idx), S_i)],
        Phi_local=model.Phi[np.ix_(S_i, S_i)], B_local=B[np.ix_(S_i, S_i)],
        inv_multiplicity=1.0 / dec.multiplicity[S_i],
        outbound=outbound, inbound_from=inbound, K_fixed=K_fixed, kalman=kalman,
        x=np.zeros(len(S_i)),
    )


def plan_parts(scaled: LinearStochasticSystem, subsystem_states: Sequence[Sequence[str]], mode: str,
               rate_hz: float, only: int | None = None, solve: bool = True, noise: bool = True) -> dict:
    """Everything a subsystem (or the coordinator) derives from the run configuration.

    In fixed mode each subsystem's gain K~_i is solved here (eq. 3-12 on its own model);
    with ``only`` = i just subsystem i's; with ``solve=False`` none (a subsystem service solves
    its own when the coordinator asks, so that all solve at once and are timed as one phase);
    with ``noise=False`` the full model holds Phi (and M in fixed mode) only, no Qd: all a
    subsystem filter needs of it.
    """
    check_mode(mode)
    dec = decompose(scaled, subsystem_states)
    model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, 1.0 / rate_hz) if noise else \
        discretize_transition(scaled.A, scaled.C, scaled.R, 1.0 / rate_hz, integral=mode == "fixed")
    B = model.M if mode == "fixed" else model.Phi
    gains: dict[int, np.ndarray] = {}
    variances: dict[int, np.ndarray] = {}   # each subsystem's own steady-state variances (scaled)
    times: dict[int, float] = {}
    if mode == "fixed" and solve:
        for i, sub in enumerate(dec.subsystems):
            if only is not None and i != only:
                continue
            m_i = dec.subsystem_model(i)
            t0 = time.perf_counter()
            what = f"subsystem {i + 1} of {len(dec.subsystems)} (states {', '.join(sub.state_names)})"
            sol = solve_or_explain(m_i, what, method="auto")   # as a subsystem service solves it
            gains[i], variances[i] = sol.K, np.diag(sol.P).copy()
            times[i] = time.perf_counter() - t0
    return {"decomposition": dec, "model": model, "B": B, "mode": mode, "gains": gains, "gain_time_s": times,
            "variances": variances}


def build_plan(scaled: LinearStochasticSystem, subsystem_states: Sequence[Sequence[str]], mode: str,
               rate_hz: float, P0: np.ndarray) -> DistributedPlan:
    parts = plan_parts(scaled, subsystem_states, mode, rate_hz)
    dec = parts["decomposition"]
    subs = [build_subsystem(parts, i, P0) for i in range(len(dec.subsystems))]
    times = [parts["gain_time_s"].get(i, 0.0) for i in range(len(subs))]
    return DistributedPlan(scaled, dec, parts["model"], mode, parts["B"], subs, times)


class CentralizedReference:
    """The centralized eq. (3-15) estimator on the same measurements, for comparison.

    x^_(k+1) = Phi x^_k + B K_E,k nu_k with K_E,k = V blockdiag(K~_i,k) U.
    """

    def __init__(self, parts: dict, P0: np.ndarray, track_covariance: bool = False,
                 K: np.ndarray | None = None) -> None:
        """track_covariance: also propagate the exact error covariance of x^ (``self.P``, scaled),
        P <- (Phi - B K C) P (Phi - B K C)^T + Qd + B K Rd K^T B^T.  K : fixed mode, the contracted
        gain of the run's design (None: the paper's, contracted from the subsystems' gains)."""
        self.P = P0.copy() if track_covariance else None
        self.dec: OverlappingDecomposition = parts["decomposition"]
        self.model: DiscreteModel = parts["model"]
        self.B = parts["B"]
        self.mode = parts["mode"]
        if self.mode == "fixed":
            self.K = K if K is not None else \
                self.dec.contract_gain([parts["gains"][i] for i in range(len(self.dec.subsystems))])
            self.kalmans = None
        else:
            from .discrete import subsystem_kalmans
            self.K = None
            self.kalmans = subsystem_kalmans(self.dec, self.model.dt_s, P0)
        self.x = np.zeros(self.model.Phi.shape[0])
        self._next_K: np.ndarray | None = None
        self.k = 0                      # steps taken
        self.covariance_history: dict[int, list[np.ndarray]] = {}  # step -> each subsystem's prior P

    HISTORY = 64

    def state(self) -> dict:
        """The mutable part of the estimator, for a checkpoint (everything else follows from the run)."""
        return {"x": self.x.copy(), "k": self.k, "P": None if self.P is None else self.P.copy(),
                "kalman_P": None if self.kalmans is None else [s.P.copy() for s in self.kalmans],
                "history": {k: [P.copy() for P in v] for k, v in self.covariance_history.items()},
                "next_K": None if self._next_K is None else self._next_K.copy()}

    def restore(self, state: dict) -> None:
        self.x, self.k, self._next_K = state["x"], state["k"], state["next_K"]
        if self.P is not None and state["P"] is not None:
            self.P = state["P"]
        if self.kalmans is not None:
            for s, P in zip(self.kalmans, state["kalman_P"]):
                s.P = P
        self.covariance_history = state["history"]

    def subsystem_covariances(self, k: int) -> list[np.ndarray] | None:
        """Each subsystem's prior covariance at step k (time-varying mode; kept for the last HISTORY
        steps): what a restarted subsystem resumes from."""
        if self.mode == "fixed":
            return None
        if k == self.k and self._next_K is None:
            return [s.P.copy() for s in self.kalmans]
        return self.covariance_history.get(k)

    def prepare(self) -> None:
        """Compute the next step's contracted gain ahead of its measurement (time-varying mode),
        so that a caller can do it while waiting."""
        if self.mode == "fixed" or self._next_K is not None:
            return
        self.covariance_history[self.k] = [s.P.copy() for s in self.kalmans]
        self.covariance_history.pop(self.k - self.HISTORY, None)
        gains = [s.gain() for s in self.kalmans]
        self._next_K = self.dec.contract_gain(gains)
        for s, g in zip(self.kalmans, gains):
            s.advance(g)

    def step(self, z_scaled: np.ndarray) -> np.ndarray:
        if self.mode == "fixed":
            K = self.K
        else:
            self.prepare()
            K, self._next_K = self._next_K, None
        nu = z_scaled - self.model.C @ self.x
        self.x = self.model.Phi @ self.x + self.B @ (K @ nu)
        self.k += 1
        if self.P is not None:
            m = self.model
            BK = self.B @ K
            F = m.Phi - BK @ m.C
            P = F @ self.P @ F.T + m.Qd + BK @ m.Rd @ BK.T
            self.P = 0.5 * (P + P.T)
        return self.x


def run_in_process(plan: DistributedPlan, measurements_scaled: np.ndarray) -> np.ndarray:
    """Drive the subsystem filters with direct message passing (no network): (steps + 1, n) contracted estimates."""
    steps = measurements_scaled.shape[0]
    out = np.zeros((steps + 1, plan.system.n_states))
    for sub in plan.subsystems:
        sub.x = np.zeros(sub.n_states)
    for k in range(steps):
        z = measurements_scaled[k]
        stacked = {}
        outbox = {}
        for sub in plan.subsystems:
            xc = stacked[sub.index] = sub.stacked(sub.correction(sub.innovation(z)))
            outbox[sub.index] = dict(sub.messages(xc))
            sub.after_send()
        for sub in plan.subsystems:
            received = [outbox[j][sub.index] for j in sub.inbound_from]
            sub.advance(stacked[sub.index], received)
        out[k + 1] = plan.contract([s.x for s in plan.subsystems])
    return out
