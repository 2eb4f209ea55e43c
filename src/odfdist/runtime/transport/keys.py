"""Key expressions, built by one helper.

All keys of a run live under ``odf/<run>/``; the table of them (what each carries, who publishes
and who hears it) is in docs/design.md, "The wire protocol: keys".

Service names: ``coordinator``, ``source``, ``subsystem-<i>`` (i = 1 .. K).  Putting the
sender in the key lets an access-control list allow each service only its own keys.
"""

from __future__ import annotations

import re

from ...errors import InputError

PREFIX = "odf"
RUN_ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_run_id(run: str, name: str = "run id") -> str:
    """A run id is part of every key expression and of file names: 1 to 64 of A-Z a-z 0-9 _ -."""
    if not isinstance(run, str) or not RUN_ID_PATTERN.match(run):
        raise InputError(f"{name}: {run!r} must be 1 to 64 of A-Z a-z 0-9 _ - (it is part of key expressions "
                         "and file names)")
    return run


def subsystem_name(index: int) -> str:
    """Service name of 1-based subsystem ``index``."""
    return f"subsystem-{index}"


def sender_index(sender: str) -> int:
    """The 1-based index of a ``subsystem-<i>`` service name; -1 for any other name."""
    head, _, tail = sender.rpartition("-")
    return int(tail) if head == "subsystem" and tail.isascii() and tail.isdigit() else -1


def sender_fits(msg, key: str) -> bool:
    """Whether ``msg`` (a wire.Message received on ``key``) comes from a service that may send it:
    measurements from the source; control, configuration and checkpoints from the coordinator;
    subsystem i's exchanges (on exchange/<to>/<i>) and estimates (on estimate/<i>) from
    subsystem-<i> only; a status from the service its key names; gain requests from the
    coordinator (or the bench) and the replies on gain/reply/<i> from subsystem-<i>; a moving-base
    run's epochs (on gain/request/<i>) from the coordinator, their answers (gain/reply/<i>) from subsystem-<i>."""
    last = key.rsplit("/", 1)[-1]
    sender, kind = msg.sender, msg.type
    if kind == "measurement":
        return sender == "source"
    if kind in ("control", "config", "subsystem_config", "checkpoint"):
        return sender == "coordinator"
    if kind == "status":
        return sender == last
    if kind == "exchange":
        return sender == subsystem_name(last) and str(msg.body.to) == key.rsplit("/", 2)[-2]
    if kind == "estimate":
        return sender == subsystem_name(last) and str(msg.body.index) == last
    if kind == "gain_request":
        return sender in ("coordinator", "bench")
    if kind == "motion_epoch":
        return sender == "coordinator"
    if kind in ("gain_reply", "motion_gain"):
        return sender == subsystem_name(last)
    return False


def receivers_of(key: str):
    """Who hears a message put (or a reply given) on ``key`` (a key expression of a run): a predicate
    on service names, for the seal's tags (linkkeys: one per receiver the sender has a link to)."""
    parts = key.split("/")[2:]
    head = parts[0] if parts else ""
    subsystem = lambda name: name.startswith("subsystem-")  # noqa: E731
    if head == "measurement":
        return lambda name: name == "coordinator" or subsystem(name)
    if head == "control":
        return (lambda name: name == "source") if parts[1:] == ["ack"] else (lambda name: name != "coordinator")
    if head in ("status", "estimate"):
        return lambda name: name == "coordinator"
    if head == "exchange" and len(parts) > 1:
        return lambda name, to=parts[1]: name == f"subsystem-{to}"
    if head in ("config", "checkpoint") and len(parts) > 1 or head == "gain" and parts[1:2] == ["request"]:
        return lambda name, index=parts[-1]: name == f"subsystem-{index}"
    if head == "config":
        return lambda name: name != "coordinator"
    if head == "gain":   # a reply: the coordinator, and the peers weighing their overlap by it
        return lambda name: name == "coordinator" or subsystem(name)
    return lambda name: True


class Keys:
    """The key expressions of one run."""

    def __init__(self, run: str) -> None:
        self.run = check_run_id(run)
        self.root = f"{PREFIX}/{run}"
        self._receivers: dict[str, object] = {}

    def receivers(self, key: str):
        """:func:`receivers_of`, kept per key."""
        found = self._receivers.get(key)
        if found is None:
            found = self._receivers[key] = receivers_of(key)
        return found

    @property
    def config(self) -> str:
        return f"{self.root}/config"

    def subsystem_config(self, index: int | str = "*") -> str:
        return f"{self.root}/config/{index}"

    @property
    def control(self) -> str:
        return f"{self.root}/control"

    @property
    def ack(self) -> str:
        return f"{self.root}/control/ack"

    @property
    def attitude(self) -> str:
        return f"{self.root}/attitude"

    def status(self, service: str = "*") -> str:
        return f"{self.root}/status/{service}"

    @property
    def measurement(self) -> str:
        return f"{self.root}/measurement"

    def exchange(self, to: int | str, sender: int | str = "*") -> str:
        return f"{self.root}/exchange/{to}/{sender}"

    def estimate(self, index: int | str = "*") -> str:
        return f"{self.root}/estimate/{index}"

    def alive(self, service: str = "*") -> str:
        return f"{self.root}/alive/{service}"

    def checkpoint(self, index: int | str) -> str:
        return f"{self.root}/checkpoint/{index}"

    def gain_request(self, index: int | str = "*") -> str:
        return f"{self.root}/gain/request/{index}"

    def gain_reply(self, index: int | str = "*") -> str:
        return f"{self.root}/gain/reply/{index}"

    @property
    def alive_all(self) -> str:
        return f"{self.root}/alive/**"
