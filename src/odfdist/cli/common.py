"""What every command shares: option groups, scenario options, output (table or JSON), progress."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from ..errors import InputError
from ..model.alignment import PARAMETER_NAMES, SENSOR_STATES, STATE_DESCRIPTION
from ..model.checks import output_folder
from ..model.scenario import load_scenario
from ..model.sensors import to_fraction
from .flags import as_flags, report_as_flags


class UsageError(InputError):
    """A command-line argument is invalid."""


class Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's default after its help (where it has one); a text with line breaks (the
    epilogs: tables of states, formats) kept as written, a one-line description wrapped."""

    def _fill_text(self, text, width, indent):
        if "\n" in text:
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)

    def _get_help_string(self, action):
        if action.default is None or action.default is False or action.default == argparse.SUPPRESS:
            return action.help
        return super()._get_help_string(action)


STATES_HELP = "states (scaled units: each state divided by its initial 1 sigma, each measurement by its noise " \
              "1 sigma):\n" + "\n".join(f"  {s:<7}{d}" for s, d in STATE_DESCRIPTION.items())


def parse_assignments(text: str, allowed: Sequence[str], option: str) -> dict[str, str]:
    """'aN=-1/20,bN=0' -> {'aN': '-1/20', 'bN': '0'}; names checked against ``allowed``."""
    out: dict[str, str] = {}
    for item in (p.strip() for p in text.split(",")):
        if not item:
            continue
        if "=" not in item:
            raise UsageError(f"{option}: {item!r} is not NAME=VALUE")
        key, value = (s.strip() for s in item.split("=", 1))
        if key not in allowed:
            raise UsageError(f"{option}: unknown name {key!r} in {text!r}; allowed: {list(allowed)}")
        if key in out:
            raise UsageError(f"{option}: {key!r} given twice in {text!r}")
        out[key] = value
    return out


def add_scenario_options(p: argparse.ArgumentParser, sensors: bool = True, general: bool = True) -> None:
    """general: the command also takes --system (any linear system)."""
    p.add_argument("--scenario", default="paper", help="built-in scenario name or a TOML file (docs/guide/numerics.md: scenarios)")
    if general:
        add_system_option(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--lat-deg", type=float, default=None,
                   help="override the scenario's latitude, deg (the model needs |lat| < 90)")
    if sensors:
        p.add_argument("--sensors", default=None,
                       help="sensor poles by the paper's names, exact or decimal, 1/s: "
                            "e.g. aN=-1/20,aE=-1/20,bN=0,bE=-1/30,bD=0 (eq. 2-2)")
        p.add_argument("--q", default=None,
                       help="noise intensities by sensor state (nablaN, nablaE: (length/s^2)^2/s; epsN, epsE, "
                            "epsD: (rad/s)^2/s), e.g. epsN=0,epsD=1e-16")


def add_design_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--design", choices=["paper", "structured", "weighted"], default="paper",
                   help="the ODF's steady-state gain: paper (each subsystem's own ARE, overlap averaged, eq. "
                        "3-13), structured (the gain of the same information pattern minimizing the actual error "
                        "covariance), weighted (the paper's gains, overlap weighted by each subsystem's own "
                        "information)")


def add_system_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--system", default=None,
                   help="any linear system instead of an alignment scenario: chain:n=400,k=8 (the oscillator "
                        "chain; more options in docs/guide/numerics.md) or a .toml / .npz system file (docs/guide/numerics.md: general systems)")


ALIGNMENT_ONLY = ("lat_deg", "sensors", "q", "units")


def add_ros_options(p: argparse.ArgumentParser) -> None:
    """--ros-keys, --ros-domain: how a ros2:/TOPIC stream is named on Zenoh (odfdist.ros2)."""
    p.add_argument("--ros-keys", choices=["rmw_zenoh", "bridge"], default="rmw_zenoh",
                   help="ros2:/TOPIC keys: rmw_zenoh (<domain>/<topic>/<type>/<hash>, attachment, liveliness) or "
                        "zenoh-bridge-ros2dds (<topic>)")
    p.add_argument("--ros-domain", type=int, default=0, help="the ROS domain id (rmw_zenoh keys)")


def scenario_from_args(args):
    """The problem the options name: a GeneralSystem for --system, else the alignment Scenario."""
    if getattr(args, "system", None):
        from ..model.general import load_system

        for name in ALIGNMENT_ONLY:
            if getattr(args, name, None) not in (None, False):
                raise UsageError(f"--{name.replace('_', '-')}: applies to the alignment scenarios, not to "
                                 f"--system {args.system}")
        if getattr(args, "scenario", "paper") != "paper":
            raise UsageError(f"--scenario {args.scenario} and --system {args.system}: give one of them")
        return load_system(args.system)
    scenario = load_scenario(args.scenario)
    if getattr(args, "units", None):
        scenario = scenario.converted(args.units)
    if getattr(args, "lat_deg", None) is not None:
        from dataclasses import replace

        from ..model.earth import check_latitude
        scenario = replace(scenario, lat_deg=check_latitude(args.lat_deg, "--lat-deg"))
    if getattr(args, "sensors", None):
        values = parse_assignments(args.sensors, PARAMETER_NAMES, "--sensors")
        for key, value in values.items():
            pole = to_fraction(value, f"--sensors {key}")
            try:
                finite = math.isfinite(float(pole))
            except OverflowError:
                finite = False
            if not finite:
                raise UsageError(f"--sensors: {key}={value} is out of range (a pole in 1/s, e.g. -1/20)")
        scenario = scenario.with_parameters(**values)
    if getattr(args, "q", None):
        q = {}
        for key, value in parse_assignments(args.q, SENSOR_STATES, "--q").items():
            try:
                q[key] = float(value)
            except ValueError:
                raise UsageError(f"--q: {key}={value!r} is not a number") from None
            if not (math.isfinite(q[key]) and q[key] >= 0):
                raise UsageError(f"--q: {key}={value!r} must be a finite number >= 0")
        scenario = scenario.with_noise(**q)
    return scenario


def output_dir(path: str, option: str = "--out") -> Path:
    """A folder to write into, named ``option`` in errors (created if needed)."""
    return output_folder(path, option)


def json_safe(value: Any) -> Any:
    """The same structure with every NaN or infinite float as None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and hasattr(value, "dtype"):   # a numpy scalar
        return json_safe(value.item())
    return value


def dumps(payload: Any) -> str:
    """Strict JSON (never NaN); undefined numbers are null; the library's parameters in its texts
    written as their flags (flags.as_flags)."""
    return json.dumps(report_as_flags(json_safe(payload)), indent=2, allow_nan=False, default=float)


def warn(warnings) -> None:
    """Each warning (imu.physics.LogWarning.to_dict's) on stderr in one line, its parameters as flags."""
    for w in warnings:
        sys.stderr.write(f"warning: {w['quantity']}: {as_flags(w['message'])}\n")


def emit(args, payload: dict, table: str) -> None:
    sys.stdout.write(dumps(payload) + "\n" if args.json else as_flags(table.rstrip()) + "\n")
    sys.stdout.flush()


def progress_bar(label: str):
    """A progress callback writing a bar to stderr when it is a terminal."""
    if not sys.stderr.isatty():
        return None
    start = time.perf_counter()

    def update(done: int, total: int) -> None:
        if total <= 0:   # a live stream's length is not known ahead: the count alone
            sys.stderr.write(f"\r{label} {done} {time.perf_counter() - start:5.1f} s")
            sys.stderr.flush()
            return
        if done != total and done % max(1, total // 100):
            return
        width = 30
        filled = int(width * done / max(total, 1))
        elapsed = time.perf_counter() - start
        sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total} {elapsed:5.1f} s")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return update


def yes_no(flag: bool) -> str:
    return "yes" if flag else "NO"


def fmt(value: float | None, spec: str, undefined: str = "undefined") -> str:
    """A number formatted, or a word where it is undefined (None, NaN)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return undefined
    return format(value, spec)


def numbers(text: str, count: int, option: str) -> tuple[float, ...]:
    """'0.2,0.3,0.05' -> three floats, for the imu-sim vector options."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{option}: {text!r} is not {count} comma-separated numbers") from None
    if len(values) != count:
        raise UsageError(f"{option}: {text!r} is not {count} comma-separated numbers")
    return values
