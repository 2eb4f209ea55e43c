"""The coordinator's replies to the services' queries: the run's configuration, each subsystem's
own configuration, a subsystem's checkpoint.  Polled from the main loop (never in a Zenoh
callback), at most QUERIES_PER_LOOP a call, so that a flood of queries cannot starve the run."""

from __future__ import annotations

import numpy as np

from ...transport import wire
from ...transport.keys import receivers_of
from ...transport.service import refusal_payload

QUERIES_PER_LOOP = 16   # a flood of queries cannot starve the run: the rest wait for the next loop
QUERY_POLL_S = 0.01     # queries (configuration, checkpoints) are answered within this long while the run steps


class Replies:
    """What the coordinator answers, from its state (``coord``: the Coordinator, read only)."""

    def __init__(self, coord, config_bytes: bytes) -> None:
        self.coord = coord
        self.config_bytes = config_bytes
        self._subsystem_configs: list[bytes] | None = None   # encoded, subsystem i at [i - 1]

    def config(self, key: str) -> bytes:
        return self.config_bytes

    def subsystem_config(self, key: str) -> bytes | str:
        """The reply to a subsystem's query for its own configuration (every subsystem's encoded at
        the first query), or the reason there is none."""
        from ...run.runconfig import subsystem_configs

        coord = self.coord
        index = key.rsplit("/", 1)[1]
        if not (index.isascii() and index.isdigit() and 1 <= int(index) <= coord.K):
            return f"--index: {index} is not a subsystem of run {coord.svc.run!r} (it has {coord.K}: 1 .. {coord.K})"
        if self._subsystem_configs is None:
            run_key = getattr(coord.svc, "key", None)
            self._subsystem_configs = [
                wire.encode(c, run=coord.svc.run, step=0, sender="coordinator", key=run_key,
                            receivers=receivers_of(coord.svc.keys.subsystem_config(c.index)))
                for c in subsystem_configs(coord.parts, coord.config, coord.filters)]
        return self._subsystem_configs[int(index) - 1]

    def checkpoint(self, key: str) -> bytes | None:
        """The checkpoint message for ``odf/<run>/checkpoint/<index>``, or None."""
        coord = self.coord
        tail = key.rsplit("/", 1)[1]
        index = int(tail) if tail.isascii() and tail.isdigit() else -1
        if index not in coord.steps.checkpoints:
            return None
        step, x = coord.steps.checkpoints[index]
        P = np.zeros((0, 0))
        if coord.config.mode == "time-varying" and coord.steps.reference is not None:
            covs = coord.steps.reference.subsystem_covariances(step)
            if covs is None:
                return None
            P = covs[index - 1]
        # without the centralized trajectory beside the run a time-varying subsystem replays its own
        # covariance recursion to the step (it does not depend on the measurements)
        return wire.encode(wire.Checkpoint(index, x, P), run=coord.svc.run, step=step, sender="coordinator",
                           key=getattr(coord.svc, "key", None), receivers=receivers_of(key))


def serve_queries(queryable, reply, key: bytes | None) -> None:
    """Answer pending queries of a queryable, at most QUERIES_PER_LOOP per call.  ``reply(key)``:
    the payload, or None ("no such checkpoint") or a string saying why there is none (sent tagged
    under the run's ``key``)."""
    for _ in range(QUERIES_PER_LOOP):
        query = queryable.try_recv()
        if query is None:
            return
        query_key = str(query.key_expr)
        payload = reply(query_key)
        if payload is None or isinstance(payload, str):
            query.reply_err(refusal_payload(payload or "no such checkpoint", key, query_key))
        else:
            query.reply(query.key_expr, payload)
