"""The wire: every message odfdist services exchange, one layer a module.

The protocol (the seal and its key per link, the frame byte by byte, the msgpack envelope,
bundles, the step and what each side does on a lost, repeated or late message) is written down
in docs/design.md, "The wire protocol"; this package implements it, one layer a module:
:mod:`.seal` (the tags, a key per link), :mod:`.schema` (the message bodies and their checks),
:mod:`.frame` (the four messages of every step), :mod:`.bundle` (several messages, one put) and
:mod:`.envelope` (encoding and decoding any message through them).  In short: each message body is one
frozen dataclass below, whose fields and their types are the schema (a misspelt field fails
where the message is built, at the sender); :func:`encode` seals and encodes it (a frame for the
four messages of every step, else the envelope), :func:`decode` verifies the tag meant for this
receiver before it unpacks anything and checks everything else, raising :class:`WireError` with a
short ``reason`` code (counted by the services) and a message naming the field and the value.

Message types (``TYPE`` of each body class)
-------------------------------------------
``config``       :class:`Config`       coordinator -> source (reply to a query): system, decomposition, mode, rate, steps, seed
``subsystem_config`` :class:`SubsystemConfig` coordinator -> subsystem i (reply to a query): its own blocks,
                                       model and prior covariance, never the full system's matrices
``status``       :class:`Status`       any -> coordinator: ready / done, with pid and details (gain time, counters)
``control``      :class:`Control`      coordinator -> all: start, stop, ack (step k completed)
``measurement``  :class:`Measurement`  source -> subsystems, coordinator: z_k in the system's units, its time
``exchange``     :class:`Exchange`     subsystem i -> subsystem j: what j adds to its next states for step k
                                       (compensation + correction, scaled)
``estimate``     :class:`Estimate`     subsystem -> coordinator, with its exchanges: its own advance and the
                                       contributions it sent (scaled), from which the coordinator has
                                       x^[S_i] at step k + 1; the gain of step k at a step it checks
                                       (--check N, time-varying)
``checkpoint``   :class:`Checkpoint`   coordinator -> a (re)starting subsystem (reply to a query): its states
                                       x^[S_i] at the last completed step, and its prior covariance in
                                       time-varying mode (else an empty array)
``gain_request`` :class:`GainRequest`  coordinator -> subsystem i in a run's gain phase: solve your own
                                       gain (empty arrays), apply these rows (``K``, the structured design)
                                       or weigh your overlap (``information``, the weighted design);
                                       bench -> subsystem i (--gains-only): a model to solve (scaled A,
                                       W = G Q G^T, C, R)
``gain_reply``   :class:`GainReply`    subsystem i -> coordinator or bench: its gain K~_i, the solve time,
                                       the ARE residual (or an error), its own variances or weights
``motion_epoch`` :class:`MotionEpoch`  coordinator -> subsystem i of a moving-base run (on gain/request/<i>):
                                       its blocks of each filter step's error model since the last GNSS
                                       fix and of the fix's H and R (its P~_i to start from, at the first
                                       epoch or after a restart)
``motion_gain``  :class:`MotionGain`   subsystem i -> coordinator (on gain/reply/<i>): its own gain K~_i and
                                       covariance P~_i after the fix, its CPU time (or an error)
"""

from .bundle import BUNDLE_MARK, BUNDLE_MAX, bundle, is_bundle, unbundle
from .envelope import decode, encode
from .frame import COMMAND_CODES, FRAME_CODES, FRAME_HEADER_BYTES, FRAME_MAGIC, FRAME_VERSION, decode_frame, encode_frame
from .schema import (
    ARRAY_KEYS,
    BODY_TYPES,
    ENVELOPE_KEYS,
    MAX_STEP,
    NO_COVARIANCE,
    SCHEMA_VERSION,
    SCHEMAS,
    STEP_WINDOW,
    Body,
    Checkpoint,
    Command,
    Config,
    Control,
    Estimate,
    Exchange,
    GainReply,
    GainRequest,
    Measurement,
    Message,
    MotionEpoch,
    MotionGain,
    ServiceState,
    Status,
    SubsystemConfig,
    WireError,
    decode_array,
    decode_system,
    encode_array,
    encode_system,
)
from .seal import (
    ANY_RECEIVER,
    MAC_BYTES,
    OTHER_SENDER,
    mac,
    open_shared,
    opened,
    seal,
    seal_shared,
    sealed,
    service_id,
    tag_context,
    unseal,
)

__all__ = [
    "ANY_RECEIVER", "ARRAY_KEYS", "BODY_TYPES", "BUNDLE_MARK", "BUNDLE_MAX", "COMMAND_CODES", "ENVELOPE_KEYS",
    "FRAME_CODES", "FRAME_HEADER_BYTES", "FRAME_MAGIC", "FRAME_VERSION", "MAC_BYTES", "MAX_STEP", "NO_COVARIANCE", "OTHER_SENDER",
    "SCHEMAS", "SCHEMA_VERSION", "STEP_WINDOW", "Body", "Checkpoint", "Command", "Config", "Control", "Estimate",
    "Exchange", "GainReply", "GainRequest", "Measurement", "Message", "MotionEpoch", "MotionGain", "ServiceState", "Status", "SubsystemConfig",
    "WireError", "bundle", "decode", "decode_array", "decode_frame", "decode_system", "encode", "encode_array",
    "encode_frame", "encode_system", "is_bundle", "mac", "open_shared", "opened", "seal", "seal_shared", "sealed",
    "service_id", "tag_context", "unbundle", "unseal",
]
