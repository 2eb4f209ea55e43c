"""The services of a run as the coordinator sees them: each one's ready and final statuses, its
liveliness, the ones lost while the run goes and their recoveries.  It decides nothing: the state
machine asks it and pauses, resumes or fails the run."""

from __future__ import annotations

import time
from dataclasses import dataclass

from ...transport.keys import subsystem_name
from ..steprecords import Lost

STATUS_MAX_BYTES = 64 * 1024   # a status holds a pid and counters


@dataclass(frozen=True)
class Recovery:
    """What a paused run's services allow: ``back`` (service, s gone) came back now; ``failure``: why
    the run cannot wait longer; ``resumed``: every lost service is back, the run may go on."""

    back: tuple[tuple[str, float], ...]
    failure: str | None
    resumed: bool


class ServiceRoster:
    """``expected``: the source and every subsystem (``subsystem-<i>``); ``ready``, ``done``: each
    one's last ready and final status (pid and counters); ``lost``: gone while the run goes (not
    back yet); ``recoveries``: those that came back, with the pause each caused."""

    def __init__(self, n_subsystems: int) -> None:
        self.expected = ["source"] + [subsystem_name(i) for i in range(1, n_subsystems + 1)]
        self.ready: dict[str, dict] = {}
        self.done: dict[str, dict] = {}
        self.alive: set[str] = set()
        self.lost: dict[str, Lost] = {}
        self.recoveries: list[dict] = []

    def status(self, sender: str, ready: bool, entry: dict) -> bool:
        """A ready or final status; True where a ready one comes from another process than the last
        (a restarted service)."""
        before = self.ready.get(sender)
        (self.ready if ready else self.done)[sender] = entry
        return ready and before is not None and before.get("pid") != entry.get("pid")

    def missing(self) -> list[str]:
        """The expected services not ready yet."""
        return [s for s in self.expected if s not in self.ready]

    def gain_pending(self) -> bool:
        """Whether a subsystem said it is ready with its gain still to solve (a fixed-mode run's)."""
        return any(self.ready.get(name, {}).get("gain_pending") for name in self.expected if name.startswith("subsystem-"))

    def collected(self) -> bool:
        """Every service that was ready has sent its final status."""
        return all(s in self.done for s in self.expected if s in self.ready)

    def liveliness(self, service: str, alive: bool) -> bool:
        """A liveliness change; True where an expected service, not already lost, is gone."""
        if alive:
            self.alive.add(service)
            return False
        self.alive.discard(service)
        return service in self.expected and service not in self.lost

    def lose(self, service: str, now: float, step: int) -> None:
        self.lost[service] = Lost(service, now, step, time.time())

    def back(self, now: float, step: int) -> list[tuple[str, float]]:
        """The lost services alive again, each with how long it was gone (s); recorded as recoveries."""
        out = []
        for service in [s for s in self.lost if s in self.alive]:
            entry = self.lost.pop(service)
            self.recoveries.append({"service": service, "step": entry.step, "wall": entry.wall,
                                    "paused_s": now - entry.at, "resumed_step": step})
            out.append((service, now - entry.at))
        return out

    def overdue(self, now: float, timeout_s: float) -> list[str]:
        """The lost services gone longer than ``timeout_s``."""
        return [s for s, e in self.lost.items() if now - e.at > timeout_s]

    def restore(self, ready: dict[str, dict], recoveries: list[dict]) -> None:
        """A resumed coordinator's: the services its predecessor had seen ready, and its recoveries."""
        self.ready, self.recoveries = ready, recoveries

    def recover(self, now: float, step: int, timeout_s: float) -> Recovery:
        """A paused run at ``step``: who is back, and whether it fails (a service gone longer than
        ``timeout_s``), waits or resumes.  A restarted service restores its checkpoint before it
        declares its liveliness token, and a reconnected one never lost its state."""
        back = tuple(self.back(now, step))
        overdue = self.overdue(now, timeout_s) if self.lost else []
        failure = (f"{overdue} did not come back within --recover-timeout-s {timeout_s:g} "
                   f"(lost at step {self.lost[overdue[0]].step})") if overdue else None
        return Recovery(back, failure, not self.lost)
