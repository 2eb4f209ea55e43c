"""Where a grade comes from: a preset's name, a TOML file of its figures (:mod:`.grade`) or a
Kalibr imu.yaml (:mod:`.kalibr`), as ``--grade`` takes it."""

from __future__ import annotations

import tomllib
from pathlib import Path

from ..errors import InputError
from .grade import PRESETS, Grade, grade_from_mapping
from .kalibr import grade_from_kalibr, read_kalibr


def load_grade(name_or_path: str) -> Grade:
    """A preset by name, a TOML file or a Kalibr imu.yaml (``.yaml``, :mod:`.kalibr`) by path (``--grade``)."""
    if name_or_path in PRESETS:
        return PRESETS[name_or_path]
    p = Path(name_or_path)
    if not p.is_file():
        raise InputError(f"`grade`: {name_or_path!r} is neither a preset {list(PRESETS)} nor a file")
    if p.suffix.lower() in (".yaml", ".yml"):   # Kalibr's imu.yaml
        return grade_from_kalibr(read_kalibr(p), str(p))
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"`grade`: {name_or_path!r}: not a readable TOML file ({exc})") from None
    return grade_from_mapping(data, str(p))
