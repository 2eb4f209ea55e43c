"""Bundles (docs/design.md, "The wire protocol: bundles"): several messages put on one key at once,
each sealed by itself and checked as if it had come alone."""

from __future__ import annotations

import struct

from .schema import WireError

# ------------------------------------------------------------------ bundles (several messages, one put)
BUNDLE_MARK = 253     # a bundle's first byte: no service's seal id (service_id), no frame's, no msgpack map's
BUNDLE_MAX = 64       # messages in one bundle at most
_BUNDLE_HEAD = struct.Struct("<BB")
_PART_LENGTH = struct.Struct("<I")


def bundle(payloads) -> bytes:
    """Several messages put on one key as one Zenoh put: ``BUNDLE_MARK | count (u8) | count x
    (length (u32 LE) | payload)``, each payload a whole message, sealed by itself (:func:`encode`).
    The bundle adds no trust: every message in it is checked as if it had come alone."""
    if not 1 <= len(payloads) <= BUNDLE_MAX:
        raise WireError("field", f"bundle: {len(payloads)} messages (1 to {BUNDLE_MAX})")
    parts = [_BUNDLE_HEAD.pack(BUNDLE_MARK, len(payloads))]
    for payload in payloads:
        parts += (_PART_LENGTH.pack(len(payload)), payload)
    return b"".join(parts)


def is_bundle(payload) -> bool:
    return len(payload) > 0 and payload[0] == BUNDLE_MARK


def unbundle(payload: bytes, max_part_bytes: int) -> list[bytes]:
    """The messages of a bundle, each at most ``max_part_bytes`` (checked, like the whole bundle's
    size, before anything is sliced); WireError "size" or "malformed" otherwise."""
    if len(payload) > _BUNDLE_HEAD.size + BUNDLE_MAX * (_PART_LENGTH.size + max_part_bytes):
        raise WireError("size", f"bundle: {len(payload)} bytes exceeds {BUNDLE_MAX} messages of {max_part_bytes}")
    if len(payload) < _BUNDLE_HEAD.size:
        raise WireError("malformed", "bundle: no count")
    count, at, parts = payload[1], _BUNDLE_HEAD.size, []
    if not 1 <= count <= BUNDLE_MAX:
        raise WireError("malformed", f"bundle: {count} messages (1 to {BUNDLE_MAX})")
    for _ in range(count):
        if at + _PART_LENGTH.size > len(payload):
            raise WireError("malformed", f"bundle: {count} messages announced, {len(parts)} present")
        (length,), at = _PART_LENGTH.unpack_from(payload, at), at + _PART_LENGTH.size
        if length > max_part_bytes:
            raise WireError("size", f"bundle: a message of {length} bytes exceeds {max_part_bytes}")
        if at + length > len(payload):
            raise WireError("malformed", f"bundle: a message of {length} bytes, {len(payload) - at} left")
        parts.append(payload[at:at + length])
        at += length
    if at != len(payload):
        raise WireError("malformed", f"bundle: {len(payload) - at} bytes after its {count} messages")
    return parts
