"""``odfdist subsystem --index I --motion``: one subsystem filter of a moving-base run.

It holds only its own covariance P~_i (imu.motion.gains.SubsystemRecursion, the code the in-process
ODF runs).  Each GNSS epoch (wire.MotionEpoch on gain/request/<i>) brings its blocks of the error
model of every filter step since the last fix and of the fix's H and R; it predicts P~_i over the
steps, takes its own gain K~_i, updates P~_i and answers (wire.MotionGain on gain/reply/<i>).  An
epoch it has answered already (the coordinator's nudge) is answered again from the reply it
kept, never applied twice; one it cannot take (no covariance yet: restarted; blocks of the wrong
shape; an epoch out of order) gets an error answer naming why, and the service goes on.
docs/design.md, "Moving-base runs over the network", is the protocol.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from ...imu.motion.gains import OdfStructure, SubsystemRecursion
from ..transport import wire
from ..transport.faults import hang_here, hang_step
from ..transport.processstats import max_rss_mb, rss_mb
from ..transport.service import Service

log = logging.getLogger("odfdist")
READY_REPEAT_S = 1.0
MAX_STEPS_AN_EPOCH = 100_000   # filter steps between two fixes at most (the message's bound, checked)


class MotionSubsystem:
    """The subsystem's state: its recursion (None until the coordinator sends P~_i), the last epoch
    answered and its answer, and its CPU time on the epochs."""

    def __init__(self, consider: np.ndarray | None = None) -> None:
        self.consider = consider        # (n_i,) bool: its consider states (imu.motion.states), or None
        self.own: SubsystemRecursion | None = None
        self.epoch = 0
        self.last: wire.MotionGain | None = None
        self.cpu_s = 0.0
        self.answered = 0
        self.refused: dict[str, int] = {}

    def _refuse(self, epoch: int, reason: str, text: str) -> wire.MotionGain:
        self.refused[reason] = self.refused.get(reason, 0) + 1
        return wire.MotionGain(epoch, np.zeros((0, 0)), np.zeros((0, 0)), 0.0, text)

    def answer(self, body: wire.MotionEpoch) -> wire.MotionGain:
        """The answer to one epoch (module docstring)."""
        if self.last is not None and body.epoch == self.epoch:
            return self.last                                   # a nudge: the kept answer
        n = body.P.shape[0] if body.P.size else (len(self.own.P) if self.own is not None else -1)
        if n < 0:
            return self._refuse(body.epoch, "state", wire.NO_COVARIANCE)   # restarted: the coordinator sends P~_i
        if body.P.size == 0 and body.epoch != self.epoch + 1:
            return self._refuse(body.epoch, "order", f"epoch {body.epoch} after {self.epoch}: no covariance for it")
        s = body.F.shape[0] if body.F.ndim == 3 else -1
        m = body.H.shape[0] if body.H.ndim == 2 else -1
        if (body.P.size and body.P.shape != (n, n)) or not 0 <= s <= MAX_STEPS_AN_EPOCH \
                or body.F.shape != (s, n, n) or body.Qc.shape != (s, n, n) or m < 1 \
                or body.H.shape != (m, n) or body.R.shape != (m, m) or body.T.shape != (s,) \
                or not np.all(body.T > 0):
            shapes = ", ".join(f"{name} {'x'.join(map(str, a.shape)) or 'scalar'}" for name, a in
                               (("F", body.F), ("Qc", body.Qc), ("H", body.H), ("R", body.R), ("P", body.P), ("T", body.T)))
            positive = "" if not body.T.size or np.all(body.T > 0) else ", a step length not > 0"
            return self._refuse(body.epoch, "shape", f"epoch {body.epoch}: blocks of shapes {shapes}{positive} do "
                                f"not fit {n} states")
        c0 = time.thread_time()
        own = SubsystemRecursion(body.P, self.consider) if body.P.size else self.own
        for F_i, Qc_i, T in zip(body.F, body.Qc, body.T):
            own.predict(F_i, Qc_i, float(T))
        try:
            K = own.update(body.H, body.R)
        except np.linalg.LinAlgError as exc:
            return self._refuse(body.epoch, "singular", f"epoch {body.epoch}: H P~ H^T + R is singular ({exc})")
        cpu = time.thread_time() - c0
        self.own, self.epoch = own, body.epoch
        self.last = wire.MotionGain(body.epoch, K, own.P, cpu, "")
        self.cpu_s += cpu
        self.answered += 1
        return self.last


def run_motion_subsystem(svc: Service, index: int, stop_event: threading.Event) -> int:
    """Answer the coordinator's epochs until it says stop; ready (repeated) until the first."""
    svc.subscribe(svc.keys.gain_request(index), wire.MotionEpoch, max_bytes=8 * 1024 * 1024)
    token = svc.declare_alive()
    sub = MotionSubsystem(OdfStructure().consider[index - 1])
    hang_at = hang_step()   # test only: the epoch to hang at (alive, answering nothing)
    c0 = time.process_time()

    def answer(msg: wire.Message) -> None:
        nonlocal hang_at
        if hang_at is not None and msg.body.epoch >= hang_at:
            hang_here(stop_event)
            hang_at = None
        reply = sub.answer(msg.body)
        if reply.error:
            log.warning("epoch %d: %s", msg.body.epoch, reply.error)
        svc.send(svc.keys.gain_reply(index), reply, msg.step)

    svc.serve_requests(answer, {"index": index, "motion": True}, READY_REPEAT_S)
    svc.send_status(wire.ServiceState.DONE, {**svc.counters(), "epochs": sub.answered, "epoch_cpu_s": sub.cpu_s,
                                             "refused": sub.refused, "process_cpu_s": time.process_time() - c0,
                                             "max_rss_mb": max_rss_mb(), "rss_mb": rss_mb()})
    token.undeclare()
    return 0
