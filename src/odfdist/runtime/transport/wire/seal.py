"""The seal (docs/design.md, "The wire protocol: the seal"): one tag per receiver, keyed BLAKE2b under
the key of the link from the sender to that receiver, or one tag under a run's shared key."""

from __future__ import annotations

import functools
import hashlib
import hmac

from .schema import WireError

MAC_BYTES = 16     # a 128-bit tag


def mac(key: bytes, data, context: bytes = b"") -> bytes:
    """The tag of ``context + data`` (bytes-like) under ``key`` (at most 64 bytes): keyed BLAKE2b
    with a MAC_BYTES digest (RFC 7693 sec. 2.9, BLAKE2's own MAC mode; one call, half
    HMAC-SHA256's cost).  ``context`` binds the tag to what is not sent (a query's key)."""
    h = hashlib.blake2b(context, key=key, digest_size=MAC_BYTES)
    h.update(data)
    return h.digest()


ANY_RECEIVER = 255     # a seal's receiver id for a tag under the run's one shared key
OTHER_SENDER = 254     # the id of a sender that is none of a run's services
_SEAL_ENTRY = 1 + MAC_BYTES


@functools.lru_cache(maxsize=1024)   # a run has a few names; every seal and open asks for them
def service_id(name: str) -> int:
    """A service's id in a seal: coordinator 0, source 1, subsystem-i 1 + i (i = 1 .. 250),
    bench 252; any other name OTHER_SENDER."""
    if name == "coordinator":
        return 0
    if name == "source":
        return 1
    if name == "bench":
        return 252
    head, _, tail = name.rpartition("-")
    if head == "subsystem" and tail.isascii() and tail.isdigit() and 1 <= int(tail) <= 250:
        return 1 + int(tail)
    return OTHER_SENDER


def seal(data, sender: str, tags) -> bytes:
    """``data`` behind its seal: ``tags`` is [(receiver id, tag)] (1 to 255 of them)."""
    if not 1 <= len(tags) <= 255:
        raise WireError("mac", f"seal: {len(tags)} tags (1 to 255)")
    return b"".join((bytes((service_id(sender), len(tags))), *(bytes((r,)) + t for r, t in tags), data))


def unseal(payload) -> tuple[int, dict[int, bytes], memoryview]:
    """(sender id, {receiver id: tag}, data) of a sealed payload; WireError "mac" if it has no seal."""
    view = memoryview(payload)
    if len(view) < 2 or view[1] == 0 or len(view) <= 2 + view[1] * _SEAL_ENTRY:
        raise WireError("mac", "payload: no seal (sender, tags) before the data: not authenticated")
    count, end = view[1], 2 + view[1] * _SEAL_ENTRY
    tags = {view[2 + i * _SEAL_ENTRY]: bytes(view[3 + i * _SEAL_ENTRY:2 + (i + 1) * _SEAL_ENTRY]) for i in range(count)}
    return view[0], tags, view[end:]


def tag_context(sender_id: int, context: bytes = b"") -> bytes:
    """What a seal's tags cover besides the data: the sender's id (so that it is authenticated too)
    and the caller's context."""
    return bytes((sender_id,)) + context


def seal_shared(key: bytes, sender: str, data, context: bytes = b"") -> bytes:
    """Sealed under the run's one shared key: a single tag, for any receiver."""
    return seal(data, sender, [(ANY_RECEIVER, mac(key, data, tag_context(service_id(sender), context)))])


def open_shared(key: bytes, payload, context: bytes = b"") -> tuple[int, memoryview]:
    """(sender id, data) of a payload sealed under the shared key; WireError "mac" if its tag fails."""
    sender, tags, data = unseal(payload)
    tag = tags.get(ANY_RECEIVER)
    if tag is None or not hmac.compare_digest(tag, mac(key, data, tag_context(sender, context))):
        raise WireError("mac", "payload: its tag does not verify under the run's key (forged, or another run's)")
    return sender, data


def sealed(data, sender: str, key, receivers=None, context: bytes = b"") -> bytes:
    """``data`` sealed by ``key``: None (sent as it is), the shared run key (bytes), or a key ring
    (linkkeys.KeyRing: a tag for each of its peers that ``receivers`` (a predicate on service
    names) says hears it)."""
    if key is None:
        return bytes(data)
    if isinstance(key, (bytes, bytearray)):
        return seal_shared(key, sender, data, context)
    return key.seal(data, receivers, context)


def opened(payload, key, context: bytes = b"") -> tuple[int | None, memoryview]:
    """(sender id, data) of a payload under ``key`` (None: not sealed; bytes: the shared run key; a
    key ring: this receiver's tag under the claimed sender's link key)."""
    if key is None:
        return None, memoryview(payload)
    if isinstance(key, (bytes, bytearray)):
        return open_shared(key, payload, context)
    return key.open(payload, context)
