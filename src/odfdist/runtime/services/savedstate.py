"""The coordinator's saved state: what a restarted coordinator resumes its run from.

One file, ``state.bin`` in ``--state-dir``, written atomically after every completed step:
a magic line, the SHA-256 of the rest, then an npz of plain arrays (no pickle) with a JSON
header.  A damaged file, another run's or another configuration's state, and a finished run
are refused with a ServiceError naming the file.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..transport.service import ServiceError

STATE_FILE = "state.bin"
STATE_MAGIC = b"ODFDIST-STATE-1\n"


def config_hash(spec, steps: int) -> str:
    """What makes two runs the same run: the options (a RunSpec) that decide every number."""
    s = spec
    fields = {"scenario": s.scenario, "duration_s": s.duration_s, "rate_hz": s.rate_hz, "mode": s.mode,
              "decomposition": s.decomposition, "seed": s.seed, "imu": s.imu.to_dict() if s.imu else None,
              "steps": steps, "system": s.system, "check_every": s.check_every, "design": s.design}
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()


#: the centralized reference's state where there is none (--check N or off)
NO_REFERENCE = {"x": np.zeros(0), "k": 0, "P": None, "next_K": None, "kalman_P": None, "history": {}}


@dataclass
class SavedState:
    """The coordinator's mutable state at a completed step (everything else follows from the run)."""

    run: str
    config_hash: str
    step: int
    reference_step: int
    reference: dict                     # CentralizedReference.state(), or NO_REFERENCE
    checkpoints: dict                   # index -> (step, x^[S_i] there)
    records: dict[str, np.ndarray]      # StepRecords.arrays()
    records_meta: dict                  # max_abs_diff, max_rel_diff, latency_seen
    received_z: np.ndarray | None       # (k, m) an IMU run's measurements so far
    nudges: int
    recoveries: list
    ready: dict


def write_state(state_dir: Path, saved: SavedState) -> None:
    """Write ``saved`` atomically (a temporary file, then a rename)."""
    ref = saved.reference
    arrays = {"ref_x": ref["x"]}
    for name in ("P", "next_K"):
        if ref[name] is not None:
            arrays[f"ref_{name}"] = ref[name]
    for i, P in enumerate(ref["kalman_P"] or []):
        arrays[f"kalman_P_{i}"] = P
    for k, Ps in ref["history"].items():
        for i, P in enumerate(Ps):
            arrays[f"history_{k}_{i}"] = P
    for i, (_, x) in saved.checkpoints.items():
        arrays[f"checkpoint_{i}"] = x
    arrays.update(saved.records)
    if saved.received_z is not None:
        arrays["received_z"] = saved.received_z
    meta = {"run": saved.run, "config_hash": saved.config_hash, "step": saved.step,
            "reference_step": saved.reference_step, "reference_k": ref["k"],
            "kalmans": len(ref["kalman_P"] or []), "history": {str(k): len(v) for k, v in ref["history"].items()},
            "checkpoint_steps": {str(i): s for i, (s, _) in saved.checkpoints.items()},
            "nudges": saved.nudges, "recoveries": saved.recoveries, "ready": saved.ready, **saved.records_meta}
    buffer = io.BytesIO()
    np.savez(buffer, meta=np.array(json.dumps(meta)), **arrays)
    data = buffer.getvalue()
    tmp = state_dir / (STATE_FILE + ".tmp")
    tmp.write_bytes(STATE_MAGIC + hashlib.sha256(data).hexdigest().encode() + b"\n" + data)
    os.replace(tmp, state_dir / STATE_FILE)


def read_state(state_dir: Path, run: str, run_hash: str, steps: int) -> SavedState | None:
    """The state a previous coordinator of this run left in ``state_dir``, or None (no file)."""
    path = state_dir / STATE_FILE
    if not path.exists():
        return None
    blob = path.read_bytes()
    head, _, rest = blob.partition(b"\n")
    digest, _, data = rest.partition(b"\n")
    if head + b"\n" != STATE_MAGIC or hashlib.sha256(data).hexdigest().encode() != digest:
        raise ServiceError(f"--state-dir: {path} is damaged (its checksum does not match); remove the folder "
                           "to start the run afresh")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError) as exc:
        raise ServiceError(f"--state-dir: {path} cannot be read ({exc})") from None
    if meta.get("run") != run or meta.get("config_hash") != run_hash:
        raise ServiceError(f"--state-dir: {path} holds run {meta.get('run')!r} with another configuration, "
                           f"not this run {run!r}")
    if meta["step"] >= steps:
        raise ServiceError(f"--state-dir: {path} holds a finished run ({meta['step']} steps): nothing to "
                           "resume (use another --log-dir or --run-id for a new run)")
    reference = {
        "x": arrays["ref_x"], "k": meta["reference_k"], "P": arrays.get("ref_P"), "next_K": arrays.get("ref_next_K"),
        "kalman_P": [arrays[f"kalman_P_{i}"] for i in range(meta["kalmans"])] if meta["kalmans"] else None,
        "history": {int(k): [arrays[f"history_{k}_{i}"] for i in range(n)] for k, n in meta["history"].items()}}
    return SavedState(
        run=run, config_hash=run_hash, step=meta["step"], reference_step=meta["reference_step"], reference=reference,
        checkpoints={int(i): (s, arrays[f"checkpoint_{i}"]) for i, s in meta["checkpoint_steps"].items()},
        records={k: v for k, v in arrays.items() if k.startswith("rec_")},
        records_meta={k: meta[k] for k in ("max_abs_diff", "max_rel_diff", "latency_seen")},
        received_z=arrays.get("received_z"), nudges=meta["nudges"], recoveries=meta["recoveries"],
        ready=meta["ready"])


class StateFile:
    """A coordinator's ``--state-dir`` for one run and configuration: ``save`` after every completed
    step (before its acknowledgement), ``load`` once at start-up."""

    def __init__(self, state_dir: Path, run: str, spec, steps: int) -> None:
        self.state_dir, self.run, self.steps = Path(state_dir), run, steps
        self.hash = config_hash(spec, steps)

    def save(self, steps_saved: dict, nudges: int, recoveries: list, ready: dict) -> None:
        """steps_saved : the step assembler's state (StepAssembler.saved())."""
        write_state(self.state_dir, SavedState(run=self.run, config_hash=self.hash, nudges=nudges,
                                               recoveries=recoveries, ready=ready, **steps_saved))

    def load(self) -> SavedState | None:
        """The state a previous coordinator of this run left, or None (refused with a ServiceError
        naming the file where it cannot be this run's)."""
        return read_state(self.state_dir, self.run, self.hash, self.steps)
