"""How one service joins a run: its options (the run's id, the router's endpoints, the Zenoh
configuration and mode, the log level) and its key (a ring of its own links' keys, or the run's
one key), read from the environment or a file only its owner may read, never the command line."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ...errors import InputError
from ...model.checks import check_number
from .keys import check_run_id
from .zconfig import ZENOH_MODES, check_endpoints

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")
RUN_KEY_ENV = "ODFDIST_RUN_KEY"   # the run's secret, hex, handed by launch to its services


def service_key(key_file: str | None = None, service: str | None = None):
    """A service's key: the key ring launch handed it (linkkeys.LINK_KEYS_ENV: its own links' keys),
    else a --key-file holding its ring (JSON, as make-certs writes) or the run's one key (hex), else
    ODFDIST_RUN_KEY, else None (messages are then not authenticated)."""
    from .linkkeys import KeyRing, ring_from_environment

    if key_file is None and service is not None:
        ring = ring_from_environment(service)
        if ring is not None:
            return ring
    if key_file is not None:
        text = _secret_file(key_file)
        if text.startswith("{"):
            ring = KeyRing.from_json(text, f"--key-file {key_file}")
            if service is not None and ring.own != service:
                raise InputError(f"--key-file {key_file}: the key ring of {ring.own!r}, not of {service!r}")
            return ring
    return run_key(key_file)


def _secret_file(key_file: str) -> str:
    """The text of a key file that only its owner may read."""
    import stat

    path = Path(key_file)
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--key-file: cannot read {key_file!r} ({exc})") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise InputError(f"--key-file: {key_file!r} is readable by others (chmod 600 it)")
    return text


def run_key(key_file: str | None = None) -> bytes | None:
    """The run's secret: from ``key_file`` (--key-file; it must not be readable by others), else
    from the environment (ODFDIST_RUN_KEY), else None (messages are then not authenticated)."""
    import os

    if key_file is not None:
        text = _secret_file(key_file)
    else:
        text = os.environ.get(RUN_KEY_ENV, "").strip()
        if not text:
            return None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise InputError(f"{'--key-file ' + key_file if key_file else RUN_KEY_ENV}: not a hex key") from None
    if not 16 <= len(key) <= 64:   # 64: the longest key of the tag's keyed BLAKE2b (wire.mac)
        raise InputError(f"{'--key-file ' + key_file if key_file else RUN_KEY_ENV}: a key of {len(key)} bytes; "
                         "16 to 64")
    return key


@dataclass(frozen=True)
class ServiceOptions:
    """How one service joins a run.

    run_id : the run (None for the router); connect : router endpoints (``tcp/HOST:PORT``);
    zenoh_config : a json5 configuration instead of the shipped one; zenoh_mode : ``peer`` or
    ``client`` (None: the configuration's); config_timeout_s : how long to wait for the
    coordinator's configuration; key : the run's secret (every message tagged and checked), from
    the environment (RUN_KEY_ENV, hex) or a 0600 file, never from the command line.
    """

    run_id: str | None = None
    connect: tuple[str, ...] = ()
    zenoh_config: str | None = None
    zenoh_mode: str | None = None
    log_level: str = "INFO"
    config_timeout_s: float = 30.0
    key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.run_id is not None:
            check_run_id(self.run_id, "--run-id")
        check_endpoints("--connect", list(self.connect))
        if self.zenoh_mode is not None and self.zenoh_mode not in ZENOH_MODES:
            raise InputError(f"--zenoh-mode: {self.zenoh_mode!r} is not one of {list(ZENOH_MODES)}")
        if self.log_level not in LOG_LEVELS:
            raise InputError(f"--log-level: {self.log_level!r} is not one of {list(LOG_LEVELS)}")
        check_number(self.config_timeout_s, "--config-timeout-s", minimum=0, strict=True)
