"""The gain phase of a fixed-mode run: the run's design gain, what each subsystem is asked, and
the replies judged against the coordinator's own solve.

Every service is ready; the centralized ARE has been timed in its own process while they idle;
then every subsystem is asked at once for its own gain (eq. 3-12 on its subsystem model), the
structured design's rows, or (the weighted design, a second job) its overlap weights.  The
contracted gain must equal the coordinator's to EXACT_GAIN_TOL; the phase's figures (end to end,
critical path) feed the speedup report.
"""

from __future__ import annotations

import enum
import logging
import time
from dataclasses import dataclass

import numpy as np

from ..transport import wire
from ..run.runconfig import RunConfig

log = logging.getLogger("odfdist")
EXACT_GAIN_TOL = 1e-9   # the subsystems' gains solve the same AREs as the coordinator's: equal to rounding


class GainEvent(enum.Enum):
    """What one reply did to the phase."""

    IGNORED = "ignored"   # late or a duplicate (``GainOutcome.text`` is the rejection reason)
    FAILED = "failed"     # the run cannot go on (``text`` says why)
    WAITING = "waiting"   # more replies to come
    NEXT = "next"         # the weighted design's second job
    DONE = "done"         # the gain is in and exact: the run may start


@dataclass(frozen=True)
class GainOutcome:
    """What the phase did, and the requests (subsystem index, request) the coordinator sends now."""

    event: GainEvent
    text: str = ""
    requests: tuple[tuple[int, wire.GainRequest], ...] = ()


class GainPhase:
    """The gain phase's state.  ``K_fixed``: the run's contracted gain (scaled) by its design from
    this coordinator's own solves (parts from filters.distributed.plan_parts, solved); ``figures``:
    the phase's job, start, replies and, once done, its timings and the gain's difference."""

    def __init__(self, config: RunConfig, dec, parts: dict) -> None:
        self.config = config
        self.dec = dec
        self.K = config.n_subsystems
        self.design_rows: list[np.ndarray] | None = None    # the structured design's K~_i
        self.information: np.ndarray | None = None          # the weighted design's totals
        self.design_s = 0.0                                  # the central synthesis of the structured design
        self.K_fixed = self._design_gain(parts)
        self.figures: dict = {}

    def _design_gain(self, parts: dict) -> np.ndarray:
        """The run's contracted steady-state gain (scaled), by its design, from this coordinator's
        own solves of the subsystem AREs: what the subsystems' gains must equal."""
        from ...filters.structured import (
            information_totals,
            structured_optimal_gain,
            subsystem_rows,
            subsystem_weights,
        )

        gains = [parts["gains"][i] for i in range(self.K)]
        paper = self.dec.contract_gain(gains)
        if self.config.design == "weighted":
            variances = [parts["variances"][i] for i in range(self.K)]
            self.information = information_totals(self.dec, variances)
            weights = [subsystem_weights(self.dec, i, v, self.information) for i, v in enumerate(variances)]
            return self.dec.contract_gain(gains, weights)
        if self.config.design == "structured":
            t0 = time.perf_counter()
            result = structured_optimal_gain(self.dec.system, self.dec, paper)
            self.design_rows = subsystem_rows(self.dec, result.K)
            self.design_s = time.perf_counter() - t0
            log.info("structured gain: tr P %.6g -> %.6g in %d iterations (%.3g s)", result.start_cost, result.cost,
                     result.iterations, self.design_s)
            return result.K
        return paper

    def request(self, index: int, job: int) -> wire.GainRequest:
        """What subsystem ``index`` is asked: solve its own gain (job 1), apply its structured rows,
        or (weighted, job 2) compute its overlap weights from the complete holders' information."""
        empty = (np.zeros((0, 0)),) * 4
        if self.config.design == "structured":
            return wire.GainRequest(job, *empty, K=self.design_rows[index - 1])
        if self.config.design == "weighted" and job == 2:
            return wire.GainRequest(job, *empty, information=self.information)
        return wire.GainRequest(job, *empty)

    def restart_request(self, index: int) -> wire.GainRequest:
        """A restarted subsystem's request (it waits for its design's gain before joining)."""
        return self.request(index, 2 if self.config.design == "weighted" else 1)

    def request_again(self, index: int) -> wire.GainRequest | None:
        """The current job's request for subsystem ``index`` if its reply is still missing (it
        restarted during the phase and lost the first), else None."""
        g = self.figures
        if not g or not 1 <= index <= self.K or index in g["replies"]:
            return None
        return self.request(index, g["job"])

    def on_ready(self, index: int, restarted: bool, in_phase: bool, running: bool) -> GainOutcome:
        """A subsystem ready with its gain pending: what to ask it.  ``restarted`` during the phase
        (``in_phase``): the request its predecessor took, again; a restarted subsystem of a run
        under way (``running``, a design other than the paper's): its design's gain, which it waits
        for before joining; else nothing (the paper's design solves its own at the start)."""
        requests: list[tuple[int, wire.GainRequest]] = []
        if in_phase and restarted:
            request = self.request_again(index)
            if request is not None:
                log.info("subsystem-%d restarted during the gain phase; asking it again", index)
                requests.append((index, request))
        if 1 <= index <= self.K and self.config.design != "paper" and running:
            requests.append((index, self.restart_request(index)))
        return GainOutcome(GainEvent.WAITING, requests=tuple(requests))

    def missing(self) -> list[int]:
        """The subsystems whose reply to the current job is still missing."""
        return sorted(set(range(1, self.K + 1)) - set(self.figures.get("replies", {})))

    def begin(self) -> GainOutcome:
        """Start the phase: the requests to send, every subsystem at once."""
        self.figures = {"job": 1, "t0": time.perf_counter(), "replies": {}}
        return GainOutcome(GainEvent.WAITING, requests=tuple((i, self.request(i, 1)) for i in range(1, self.K + 1)))

    def on_reply(self, index: int, sender: str, body: wire.GainReply, in_phase: bool) -> GainOutcome:
        """One subsystem's reply (``in_phase``: the run is in its gain phase)."""
        g = self.figures
        if not in_phase or body.job != g.get("job") or not 1 <= index <= self.K or index in g["replies"]:
            return GainOutcome(GainEvent.IGNORED, "late" if not in_phase else "duplicate")
        if body.error:
            return GainOutcome(GainEvent.FAILED, f"{sender}: {body.error}")
        sub = self.dec.subsystems[index - 1]
        if self.config.design == "weighted" and g["job"] == 2 and body.variances.shape != (sub.n_states,):
            return GainOutcome(GainEvent.FAILED, f"{sender}: overlap weights of shape {body.variances.shape}, "
                                                 f"expected ({sub.n_states},)")
        if body.K.shape != (sub.n_states, len(sub.measurement_idx)):
            return GainOutcome(GainEvent.FAILED, f"{sender}: gain of shape {body.K.shape}, expected "
                                                 f"({sub.n_states}, {len(sub.measurement_idx)})")
        g["replies"][index] = body
        if len(g["replies"]) < self.K:
            return GainOutcome(GainEvent.WAITING)
        if self.config.design == "weighted" and g["job"] == 1:   # now the overlap weights, in the subsystems
            g.update(solves=g["replies"], job=2, replies={})
            return GainOutcome(GainEvent.NEXT, requests=tuple((i, self.request(i, 2)) for i in range(1, self.K + 1)))
        solves = g.get("solves", g["replies"])
        weights = [g["replies"][i].variances for i in range(1, self.K + 1)] \
            if self.config.design == "weighted" else None
        K_E = self.dec.contract_gain([g["replies"][i].K for i in range(1, self.K + 1)], weights)
        # contraction included, and a structured design's central synthesis before the requests went out
        g["end_to_end_s"] = time.perf_counter() - g["t0"] + self.design_s
        g["critical_s"] = max(r.solve_cpu_s for r in solves.values()) + self.design_s
        g["solve_wall_s"] = max(r.solve_time_s for r in solves.values())
        g["central_design_s"] = self.design_s
        # the subsystems' gains against this coordinator's own solve of the same subsystem AREs
        g["gain_rel_diff"] = float(np.abs(K_E - self.K_fixed).max() / max(np.abs(self.K_fixed).max(), 1e-300))
        if g["gain_rel_diff"] > EXACT_GAIN_TOL:
            return GainOutcome(GainEvent.FAILED, f"the subsystems' contracted gain differs from the coordinator's by "
                                                 f"{g['gain_rel_diff']:.3g} (relative)")
        log.info("gain phase: %d subsystem gains in %.4g s end to end (slowest solve %.4g s CPU)",
                 self.K, g["end_to_end_s"], g["critical_s"])
        return GainOutcome(GainEvent.DONE)
