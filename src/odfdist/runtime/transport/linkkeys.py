"""A key per link: each pair of services that talk holds its own key, and each service only its own.

The links of a run with K subsystems: coordinator-source, coordinator-subsystem i, source-
subsystem i (measurements), and subsystem i-subsystem j for neighbours only (those that exchange
contributions, from the decomposition).  Each link's key is derived from the run's master secret
(:func:`link_key`: keyed BLAKE2b-256 over the run id and the two names), by launch (or make-certs
for several hosts), and handed to each service in its :class:`KeyRing`: its name and the keys of
its own links, nothing else.

A message is sealed (:mod:`.wire`) with one tag per receiver, each under the key of the link to
that receiver; a receiver verifies the tag meant for it under the key of the link from the
sender the seal names.  So a compromised service can forge only on its own links: it holds no
key of the links between two other services, nor of theirs with the coordinator.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping

from ...errors import InputError
from . import wire
from .keys import subsystem_name

LINK_KEYS_ENV = "ODFDIST_LINK_KEYS"   # a service's key ring (JSON), handed by launch in its environment
LINK_KEY_BYTES = 32


def link_key(master: bytes, run: str, a: str, b: str) -> bytes:
    """The key of the link between services ``a`` and ``b`` (either order) of run ``run``."""
    first, second = sorted((a, b))
    return hashlib.blake2b(f"odfdist link\0{run}\0{first}\0{second}".encode(), key=master,
                           digest_size=LINK_KEY_BYTES).digest()


def run_links(n_subsystems: int, neighbours: Mapping[int, Iterable[int]] | None = None) -> list[tuple[str, str]]:
    """The links of a run: (a, b) pairs; ``neighbours`` {i: the subsystems i exchanges with} (1-based;
    None: every pair, where the decomposition is not known, as for make-certs)."""
    subs = [subsystem_name(i) for i in range(1, n_subsystems + 1)]
    links = [("coordinator", "source")] + [("coordinator", s) for s in subs] + [("source", s) for s in subs]
    pairs = set()
    for i in range(1, n_subsystems + 1):
        others = range(1, n_subsystems + 1) if neighbours is None else neighbours.get(i, ())
        for j in others:
            if j != i:
                pairs.add((min(i, j), max(i, j)))
    links += [(subsystem_name(i), subsystem_name(j)) for i, j in sorted(pairs)]
    return links


@dataclass(frozen=True)
class KeyRing:
    """One service's keys: ``own`` its name, ``peers`` {peer service: the key of their link}."""

    own: str
    peers: Mapping[str, bytes] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # what the hot path looks up: the keys by sender id, and each predicate's receivers (cached)
        object.__setattr__(self, "_by_id", {wire.service_id(p): k for p, k in self.peers.items()})
        object.__setattr__(self, "_own_id", wire.service_id(self.own))
        object.__setattr__(self, "_chosen", {})

    def seal(self, data, receivers: Callable[[str], bool] | None, context: bytes = b"") -> bytes:
        """``data`` with a tag for each peer that hears it (``receivers``; None: every peer)."""
        chosen = self._chosen.get(receivers)
        if chosen is None:
            chosen = self._chosen[receivers] = [(wire.service_id(p), k) for p, k in sorted(self.peers.items())
                                                if receivers is None or receivers(p)]
        if not chosen:
            raise wire.WireError("mac", f"seal: {self.own} holds no link to any receiver of this message")
        covered = wire.tag_context(self._own_id, context)
        return wire.seal(data, self.own, [(r, wire.mac(k, data, covered)) for r, k in chosen])

    def open(self, payload, context: bytes = b"") -> tuple[int, memoryview]:
        """(sender id, data): the tag for this service, under the key of the link from the sender the
        seal names, must verify (WireError "mac"); a sender without a link to this one never does."""
        sender_id, tags, data = wire.unseal(payload)
        key = self._by_id.get(sender_id)
        tag = tags.get(self._own_id)
        if key is None or tag is None or not hmac.compare_digest(tag, wire.mac(key, data,
                                                                                 wire.tag_context(sender_id, context))):
            raise wire.WireError("mac", f"payload: no tag for {self.own} verifies under the key of its link from "
                                        f"service {sender_id} (forged, another link's, or another run's)")
        return sender_id, data

    def to_json(self) -> str:
        return json.dumps({"own": self.own, "peers": {p: k.hex() for p, k in sorted(self.peers.items())}})

    @classmethod
    def from_json(cls, text: str, source: str) -> "KeyRing":
        try:
            data = json.loads(text)
            ring = cls(str(data["own"]), {str(p): bytes.fromhex(k) for p, k in data["peers"].items()})
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise InputError(f"{source}: not a key ring ({type(exc).__name__}: {exc})") from None
        bad = [p for p, k in ring.peers.items() if not 16 <= len(k) <= 64]
        if bad or not ring.peers:
            raise InputError(f"{source}: a key ring needs its links' keys of 16 to 64 bytes (bad: {bad or 'none given'})")
        return ring


def key_rings(master: bytes, run: str, links: Iterable[tuple[str, str]]) -> dict[str, KeyRing]:
    """Every service's ring for ``links``: {service: KeyRing}."""
    peers: dict[str, dict[str, bytes]] = {}
    for a, b in links:
        key = link_key(master, run, a, b)
        peers.setdefault(a, {})[b] = key
        peers.setdefault(b, {})[a] = key
    return {name: KeyRing(name, keys) for name, keys in peers.items()}


def ring_from_environment(service: str) -> KeyRing | None:
    """The key ring launch handed this service (LINK_KEYS_ENV), None without one; it must be this
    service's own."""
    text = os.environ.get(LINK_KEYS_ENV, "").strip()
    if not text:
        return None
    ring = KeyRing.from_json(text, LINK_KEYS_ENV)
    if ring.own != service:
        raise InputError(f"{LINK_KEYS_ENV}: the key ring of {ring.own!r}, not of {service!r}")
    return ring
