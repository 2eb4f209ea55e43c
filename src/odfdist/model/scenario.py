"""Scenario files (TOML): the numbers that define one alignment problem.

A scenario holds the latitude, Earth rate, gravity, one sensor model per sensor state,
the measurement noise, the initial 1 sigma of the navigation states and named
decompositions (lists of subsystem state lists).  The paper scenario ships with the
package (``load_scenario("paper")``).

Every field is checked on load; an error names the file, the field and the value.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from ..errors import InputError
from .alignment import (
    NAVIGATION_STATES,
    PARAMETER_TO_SENSOR,
    SENSOR_STATES,
    STATE_NAMES,
    build_alignment_model,
)
from .earth import EARTH_RATE_RAD_S, check_latitude
from .sensors import KINDS, SensorModel, to_fraction
from .system import LinearStochasticSystem
from .units import check_units, length_factor

TOP_LEVEL_KEYS = {
    "name", "units", "lat_deg", "earth_rate_rad_s", "gravity",
    "measurement_noise_psd", "initial_sigma", "sensors", "decompositions",
}
SENSOR_KEYS = {"model", "sigma", "tau_s", "q"}


class ScenarioError(InputError):
    """A scenario file or argument is invalid; the message names the field and value."""


@dataclass(frozen=True)
class Scenario:
    """One alignment problem.  Lengths are in ``units`` ("ft" or "si")."""

    name: str
    units: str
    lat_deg: float
    gravity: float
    sensors: Mapping[str, SensorModel]
    measurement_noise_psd: Mapping[str, float]
    initial_sigma: Mapping[str, float]
    decompositions: Mapping[str, tuple[tuple[str, ...], ...]] = field(default_factory=dict)
    earth_rate_rad_s: float = EARTH_RATE_RAD_S
    #: white noise driving navigation states directly (ARW on phi, VRW on velocity); the
    #: paper's model has none
    nav_noise_psd: Mapping[str, float] = field(default_factory=dict)

    def system(self) -> LinearStochasticSystem:
        """The named alignment model (n = 10, m = 2)."""
        return build_alignment_model(
            self.sensors,
            lat_deg=self.lat_deg,
            gravity=self.gravity,
            measurement_noise_psd=self.measurement_noise_psd,
            nav_sigma=self.initial_sigma,
            earth_rate_rad_s=self.earth_rate_rad_s,
            nav_noise_psd=self.nav_noise_psd,
        )

    def initial_sigma_vector(self) -> list[float]:
        """(n,) initial 1 sigma of every state in STATE_NAMES order."""
        return [
            self.sensors[s].sigma if s in self.sensors else self.initial_sigma[s] for s in STATE_NAMES
        ]

    def decomposition_states(self, name: str) -> tuple[tuple[str, ...], ...]:
        if name not in self.decompositions:
            raise ScenarioError(
                f"decomposition: {name!r} is not defined in scenario {self.name!r}; "
                f"defined: {sorted(self.decompositions)}"
            )
        return self.decompositions[name]

    def with_parameters(self, **params) -> "Scenario":
        """Replace sensor poles by the paper's parameter names: aN, aE, bN, bE, bD (1/s).

        Values may be exact strings ('-1/20').  q and sigma of each sensor are kept.
        """
        sensors = dict(self.sensors)
        for key, value in params.items():
            if key not in PARAMETER_TO_SENSOR:
                raise ScenarioError(f"sensors: unknown parameter {key!r}; known: {list(PARAMETER_TO_SENSOR)}")
            sensor = PARAMETER_TO_SENSOR[key]
            sensors[sensor] = sensors[sensor].with_alpha(to_fraction(value, key))
        return replace(self, sensors=sensors)

    def with_noise(self, **q_by_sensor) -> "Scenario":
        """Replace the noise intensity q of named sensor states."""
        sensors = dict(self.sensors)
        for key, value in q_by_sensor.items():
            if key not in sensors:
                raise ScenarioError(f"q: unknown sensor state {key!r}; known: {list(SENSOR_STATES)}")
            sensors[key] = sensors[key].with_q(float(value))
        return replace(self, sensors=sensors)

    def converted(self, units: str) -> "Scenario":
        """The same scenario in other length units ("ft" or "si")."""
        f = length_factor(self.units, check_units(units))
        sensors = {
            s: (m.scaled(f) if s.startswith("nabla") else m) for s, m in self.sensors.items()
        }
        initial = {
            s: (v * f if s in ("uN", "vE") else v) for s, v in self.initial_sigma.items()
        }
        noise = {k: v * f * f for k, v in self.measurement_noise_psd.items()}
        return replace(
            self, units=units, gravity=self.gravity * f, sensors=sensors,
            initial_sigma=initial, measurement_noise_psd=noise,
        )


def _number(source: str, path: str, value: Any, *, positive: bool = False, allow_zero: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{source}: {path} = {value!r} must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(f"{source}: {path} = {value!r} must be finite")
    if positive and (value < 0 or (value == 0 and not allow_zero)):
        raise ScenarioError(f"{source}: {path} = {value!r} must be {'> 0' if not allow_zero else '>= 0'}")
    return value


def _table(source: str, path: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{source}: {path} must be a table, got {value!r}")
    return value


def _sensor(source: str, name: str, table: Mapping[str, Any]) -> SensorModel:
    path = f"sensors.{name}"
    table = _table(source, path, table)
    unknown = sorted(set(table) - SENSOR_KEYS)
    if unknown:
        raise ScenarioError(f"{source}: {path}: unknown key(s) {unknown}; allowed: {sorted(SENSOR_KEYS)}")
    kind = table.get("model")
    if kind not in KINDS:
        raise ScenarioError(f"{source}: {path}.model = {kind!r} must be one of {list(KINDS)}")
    if "sigma" not in table:
        raise ScenarioError(f"{source}: {path}.sigma is missing (the sensor's 1 sigma)")
    sigma = _number(source, f"{path}.sigma", table["sigma"], positive=True, allow_zero=False)
    try:
        if kind == "random-constant":
            if table.get("q", 0) != 0:
                raise ScenarioError(f"{source}: {path}.q = {table['q']!r}: a random constant has q = 0")
            if "tau_s" in table:
                raise ScenarioError(f"{source}: {path}.tau_s = {table['tau_s']!r}: a random constant has no time constant")
            return SensorModel.random_constant(sigma)
        if kind == "random-walk":
            if "tau_s" in table:
                raise ScenarioError(f"{source}: {path}.tau_s = {table['tau_s']!r}: a random walk has no time constant")
            if "q" not in table:
                raise ScenarioError(f"{source}: {path}.q is missing (random-walk noise intensity)")
            q = _number(source, f"{path}.q", table["q"], positive=True, allow_zero=False)
            return SensorModel.random_walk(sigma, q)
        if "tau_s" not in table:
            raise ScenarioError(f"{source}: {path}.tau_s is missing (Gauss-Markov time constant, s)")
        _number(source, f"{path}.tau_s", table["tau_s"], positive=True, allow_zero=False)
        q = None
        if "q" in table:
            q = _number(source, f"{path}.q", table["q"], positive=True, allow_zero=True)
        return SensorModel.gauss_markov(sigma, table["tau_s"], q)
    except ScenarioError:
        raise
    except ValueError as exc:
        raise ScenarioError(f"{source}: {path}: {exc}") from None


def scenario_from_mapping(data: Mapping[str, Any], source: str = "scenario") -> Scenario:
    """Validate a parsed TOML document and build a :class:`Scenario`."""
    data = _table(source, "<top level>", data)
    unknown = sorted(set(data) - TOP_LEVEL_KEYS)
    if unknown:
        raise ScenarioError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(TOP_LEVEL_KEYS)}")
    for key in ("units", "lat_deg", "gravity", "sensors", "measurement_noise_psd", "initial_sigma"):
        if key not in data:
            raise ScenarioError(f"{source}: {key} is missing")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{source}: name = {name!r} must be a non-empty string")
    try:
        units = check_units(data["units"])
    except ValueError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    lat = _number(source, "lat_deg", data["lat_deg"])
    try:
        check_latitude(lat)
    except ValueError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    gravity = _number(source, "gravity", data["gravity"], positive=True, allow_zero=False)
    earth_rate = _number(source, "earth_rate_rad_s", data.get("earth_rate_rad_s", EARTH_RATE_RAD_S),
                         positive=True, allow_zero=False)

    sensors_table = _table(source, "sensors", data["sensors"])
    unknown = sorted(set(sensors_table) - set(SENSOR_STATES))
    if unknown:
        raise ScenarioError(f"{source}: sensors: unknown sensor state(s) {unknown}; known: {list(SENSOR_STATES)}")
    missing = [s for s in SENSOR_STATES if s not in sensors_table]
    if missing:
        raise ScenarioError(f"{source}: sensors: no model for {missing}")
    sensors = {s: _sensor(source, s, sensors_table[s]) for s in SENSOR_STATES}

    noise_table = _table(source, "measurement_noise_psd", data["measurement_noise_psd"])
    noise = {}
    for key, value in noise_table.items():
        if key not in ("vE", "uN"):
            raise ScenarioError(f"{source}: measurement_noise_psd.{key}: unknown measurement; known: ['vE', 'uN']")
        noise[key] = _number(source, f"measurement_noise_psd.{key}", value, positive=True, allow_zero=False)
    for key in ("vE", "uN"):
        if key not in noise:
            raise ScenarioError(f"{source}: measurement_noise_psd.{key} is missing")

    initial_table = _table(source, "initial_sigma", data["initial_sigma"])
    initial = {}
    for key, value in initial_table.items():
        if key not in NAVIGATION_STATES:
            raise ScenarioError(
                f"{source}: initial_sigma.{key} = {value!r}: not a navigation state {list(NAVIGATION_STATES)} "
                "(sensor states take their sensors.<name>.sigma)"
            )
        initial[key] = _number(source, f"initial_sigma.{key}", value, positive=True, allow_zero=False)
    for key in NAVIGATION_STATES:
        if key not in initial:
            raise ScenarioError(f"{source}: initial_sigma.{key} is missing")

    decompositions = {}
    for dname, subsystems in _table(source, "decompositions", data.get("decompositions", {})).items():
        path = f"decompositions.{dname}"
        if not isinstance(subsystems, list) or len(subsystems) < 1:
            raise ScenarioError(f"{source}: {path} must be a list of subsystem state lists, got {subsystems!r}")
        subs = []
        for i, states in enumerate(subsystems):
            if not isinstance(states, list) or not states or not all(isinstance(s, str) for s in states):
                raise ScenarioError(f"{source}: {path}[{i}] = {states!r} must be a non-empty list of state names")
            bad = [s for s in states if s not in STATE_NAMES]
            if bad:
                raise ScenarioError(f"{source}: {path}[{i}]: unknown state(s) {bad}; states: {list(STATE_NAMES)}")
            subs.append(tuple(states))
        uncovered = [s for s in STATE_NAMES if not any(s in sub for sub in subs)]
        if uncovered:
            raise ScenarioError(f"{source}: {path}: state(s) {uncovered} belong to no subsystem")
        decompositions[dname] = tuple(subs)

    return Scenario(
        name=name, units=units, lat_deg=lat, gravity=gravity, sensors=sensors,
        measurement_noise_psd=noise, initial_sigma=initial, decompositions=decompositions,
        earth_rate_rad_s=earth_rate,
    )


def builtin_scenarios() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("odfdist.scenarios").iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name ("paper") or a TOML file by path."""
    text_source = str(name_or_path)
    candidate = resources.files("odfdist.scenarios").joinpath(f"{text_source}.toml")
    if "/" not in text_source and not text_source.endswith(".toml") and candidate.is_file():
        raw = candidate.read_text(encoding="utf-8")
        source = f"{text_source} (built-in)"
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ScenarioError(
                f"scenario: {text_source!r} is neither a built-in scenario {builtin_scenarios()} nor a file"
            )
        raw = path.read_text(encoding="utf-8")
        source = str(path)
    try:
        data = tomllib.loads(raw)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    return scenario_from_mapping(data, source)
