"""Any linear system, for every command that takes ``--system``.

``--system`` names one of

* ``chain:n=400,k=8`` : the oscillator chain of :mod:`odfdist.model.chain` with n states and
  K overlapping subsystems (options ``overlap`` blocks, ``kappa`` 1/s^2, ``zeta``, ``q``,
  ``r``, ``seed``, ``sigma``: the initial 1 sigma of every state);
* a TOML file (``*.toml``) or a NumPy archive (``*.npz``) holding a general system:

  ==================  =========================================================
  ``name``            the system's name (default: the file's stem)
  ``states``          n state names
  ``measurements``    m measurement names
  ``noises``          p noise names (default ``w1`` .. ``wp``)
  ``A``               (n, n) state matrix, 1/s
  ``G``               (n, p) noise input matrix
  ``Q``               (p, p) process-noise intensity, or (p,) its diagonal
  ``C``               (m, n) measurement matrix
  ``R``               (m, m) measurement-noise intensity (positive definite), or (m,)
  ``initial_sigma``   (n,) initial 1 sigma of every state, in its units (> 0)
  ``decompositions``  named decompositions: name -> list of subsystems, each a list of
                      state names (an .npz file holds this table as a JSON string)
  ==================  =========================================================

A :class:`GeneralSystem` answers the same questions a :class:`~odfdist.model.scenario.Scenario`
does (``system()``, ``initial_sigma_vector()``, ``decomposition_states(name)``, ``name``,
``units``), so the set-up, the gains, the Monte Carlo and the distributed run take either.
Every error names the field and the value; a decomposition is checked against the system
(every state covered, no unknown state, a measurement for every subsystem).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import InputError
from .system import LinearStochasticSystem

CHAIN_OPTIONS = {"n": int, "k": int, "overlap": int, "kappa": float, "zeta": float, "q": float, "r": float,
                 "seed": int, "sigma": float}
FILE_KEYS = ("name", "states", "measurements", "noises", "A", "G", "Q", "C", "R", "initial_sigma", "decompositions")
MAX_STATES = 4096   # a dense system beyond this does not fit the solvers' O(n^2) memory here anyway


class SystemSpecError(InputError):
    """A --system argument or file is invalid; the message names the field and the value."""


@dataclass(frozen=True)
class GeneralSystem:
    """A named linear stochastic system with its initial 1 sigma and named decompositions.

    linear : natural units; initial_sigma : (n,) in each state's units; decompositions : name ->
    subsystems (state names); units : a label for reports (general systems carry their own).
    """

    name: str
    linear: LinearStochasticSystem
    initial_sigma: tuple[float, ...]
    decompositions: Mapping[str, tuple[tuple[str, ...], ...]] = field(default_factory=dict)
    units: str = "system"
    source: str = ""

    def system(self) -> LinearStochasticSystem:
        return self.linear

    def initial_sigma_vector(self) -> list[float]:
        return list(self.initial_sigma)

    def decomposition_states(self, name: str) -> tuple[tuple[str, ...], ...]:
        if name not in self.decompositions:
            raise SystemSpecError(f"decomposition: {name!r} is not defined for system {self.name!r}; "
                               f"defined: {sorted(self.decompositions)}")
        return self.decompositions[name]


def is_system_spec(text: str) -> bool:
    return text.startswith("chain:") or text.endswith((".toml", ".npz"))


def load_system(spec: str, option: str = "`system`") -> GeneralSystem:
    """``chain:...`` or a TOML / .npz file (module docstring)."""
    if not isinstance(spec, str) or not spec:
        raise SystemSpecError(f"{option}: {spec!r} is not a system (chain:n=N,k=K or a .toml / .npz file)")
    if spec.startswith("chain:"):
        return chain_system(spec, option)
    path = Path(spec)
    if not path.is_file():
        raise SystemSpecError(f"{option}: {spec!r} is neither chain:n=N,k=K nor a file")
    source = f"{option} {spec}"
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as data:
                raw: dict[str, Any] = {k: data[k] for k in data.files}
        except (OSError, ValueError) as exc:
            raise SystemSpecError(f"{source}: not a readable .npz archive ({exc})") from None
        for key in ("name", "decompositions"):
            if key in raw:
                raw[key] = str(raw[key])
        if "decompositions" in raw:
            try:
                raw["decompositions"] = json.loads(raw["decompositions"])
            except ValueError as exc:
                raise SystemSpecError(f"{source}: decompositions is not a JSON table ({exc})") from None
        for key in ("states", "measurements", "noises"):
            if key in raw:
                raw[key] = [str(s) for s in np.atleast_1d(raw[key])]
    elif path.suffix == ".toml":
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise SystemSpecError(f"{source}: not valid TOML: {exc}") from None
    else:
        raise SystemSpecError(f"{option}: {spec!r}: a system file ends in .toml or .npz")
    return system_from_mapping(raw, source, default_name=path.stem)


def chain_system(spec: str, option: str = "`system`") -> GeneralSystem:
    """``chain:n=400,k=8[,overlap=1,kappa=1,zeta=0.05,q=1,r=1,seed=0,sigma=1]``."""
    from .chain import chain_decompositions, oscillator_chain

    values: dict[str, Any] = {"overlap": 1, "kappa": 1.0, "zeta": 0.05, "q": 1.0, "r": 1.0, "seed": 0, "sigma": 1.0}
    given = set()
    for item in (p.strip() for p in spec[len("chain:"):].split(",")):
        if not item:
            continue
        key, sep, value = item.partition("=")
        if not sep or key not in CHAIN_OPTIONS:
            raise SystemSpecError(f"{option}: {item!r} in {spec!r} is not NAME=VALUE with NAME one of {list(CHAIN_OPTIONS)}")
        try:
            number = CHAIN_OPTIONS[key](value)
        except ValueError:
            raise SystemSpecError(f"{option}: {key}={value!r} is not {'an integer' if CHAIN_OPTIONS[key] is int else 'a number'}") from None
        if CHAIN_OPTIONS[key] is float and not math.isfinite(number):
            raise SystemSpecError(f"{option}: {key}={value!r} must be finite")
        values[key] = number
        given.add(key)
    for key in ("n", "k"):
        if key not in given:
            raise SystemSpecError(f"{option}: {spec!r} lacks {key}= (e.g. chain:n=400,k=8)")
    n, k = values["n"], values["k"]
    if not 4 <= n <= MAX_STATES or n % 2:
        raise SystemSpecError(f"{option}: n={n} must be an even number from 4 to {MAX_STATES}")
    if not 1 <= k <= n // 2:
        raise SystemSpecError(f"{option}: k={k} must be from 1 to the number of blocks n/2 = {n // 2}")
    if values["overlap"] < 0:
        raise SystemSpecError(f"{option}: overlap={values['overlap']} must be >= 0 (blocks)")
    for key in ("q", "r", "sigma"):
        if not values[key] > 0:
            raise SystemSpecError(f"{option}: {key}={values[key]} must be > 0")
    if values["zeta"] < 0 or values["kappa"] < 0:
        raise SystemSpecError(f"{option}: kappa and zeta must be >= 0")
    linear = oscillator_chain(n, kappa=values["kappa"], zeta=values["zeta"], q=values["q"], r=values["r"],
                              seed=values["seed"])
    decs = chain_decompositions(linear, k, values["overlap"])
    name = f"chain-n{n}-k{k}"
    return GeneralSystem(name, linear, (values["sigma"],) * n,
                         {d: tuple(tuple(s) for s in subs) for d, subs in decs.items()}, source=spec)


def _names(source: str, key: str, value: Any, count: int | None = None) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(s, str) and s for s in value) or not value:
        raise SystemSpecError(f"{source}: {key} must be a non-empty list of names, got {_short(value)}")
    if count is not None and len(value) != count:
        raise SystemSpecError(f"{source}: {key} has {len(value)} names; the matrices need {count}")
    return list(value)


def _array(source: str, key: str, value: Any) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise SystemSpecError(f"{source}: {key} is not a numeric array (rows of equal length), got {_short(value)}") from None
    if not np.all(np.isfinite(arr)):
        raise SystemSpecError(f"{source}: {key} holds NaN or Inf")
    return arr


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def system_from_mapping(raw: Mapping[str, Any], source: str, default_name: str = "system") -> GeneralSystem:
    """Validate a parsed system file (module docstring) and build the :class:`GeneralSystem`."""
    if not isinstance(raw, Mapping):
        raise SystemSpecError(f"{source}: top level must be a table")
    unknown = sorted(set(raw) - set(FILE_KEYS))
    if unknown:
        raise SystemSpecError(f"{source}: unknown field(s) {unknown}; fields: {list(FILE_KEYS)}")
    for key in ("states", "measurements", "A", "G", "Q", "C", "R", "initial_sigma"):
        if key not in raw:
            raise SystemSpecError(f"{source}: {key} is missing")
    A = _array(source, "A", raw["A"])
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise SystemSpecError(f"{source}: A has shape {A.shape}; it must be square (n, n)")
    n = A.shape[0]
    if n > MAX_STATES:
        raise SystemSpecError(f"{source}: A has {n} states; at most {MAX_STATES}")
    states = _names(source, "states", raw["states"], n)
    C = _array(source, "C", raw["C"])
    if C.ndim != 2 or C.shape[1] != n:
        raise SystemSpecError(f"{source}: C has shape {C.shape}; expected (m, {n})")
    m = C.shape[0]
    measurements = _names(source, "measurements", raw["measurements"], m)
    G = _array(source, "G", raw["G"])
    if G.ndim != 2 or G.shape[0] != n:
        raise SystemSpecError(f"{source}: G has shape {G.shape}; expected ({n}, p)")
    p = G.shape[1]
    noises = _names(source, "noises", raw["noises"], p) if "noises" in raw else [f"w{i + 1}" for i in range(p)]
    Q = _array(source, "Q", raw["Q"])
    Q = np.diag(Q) if Q.ndim == 1 and Q.shape == (p,) else Q
    if Q.shape != (p, p):
        raise SystemSpecError(f"{source}: Q has shape {Q.shape}; expected ({p}, {p}) or ({p},)")
    R = _array(source, "R", raw["R"])
    R = np.diag(R) if R.ndim == 1 and R.shape == (m,) else R
    if R.shape != (m, m):
        raise SystemSpecError(f"{source}: R has shape {R.shape}; expected ({m}, {m}) or ({m},)")
    sigma = _array(source, "initial_sigma", raw["initial_sigma"]).reshape(-1)
    if sigma.shape != (n,):
        raise SystemSpecError(f"{source}: initial_sigma has {sigma.size} values; expected {n}")
    bad = np.flatnonzero(~(sigma > 0))
    if bad.size:
        raise SystemSpecError(f"{source}: initial_sigma[{states[bad[0]]}] = {sigma[bad[0]]:g}; must be > 0")
    try:
        linear = LinearStochasticSystem(A=A, G=G, Q=Q, C=C, R=R, state_names=states, measurement_names=measurements,
                                        noise_names=noises)
    except InputError as exc:   # symmetry, definiteness of Q and R, duplicate names
        raise SystemSpecError(f"{source}: {exc}") from None
    name = raw.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise SystemSpecError(f"{source}: name = {_short(name)} must be a non-empty string")
    decompositions = check_decompositions(linear, raw.get("decompositions", {}), source)
    return GeneralSystem(name, linear, tuple(float(s) for s in sigma), decompositions, source=source)


def check_decompositions(linear: LinearStochasticSystem, table: Any, source: str) -> dict[str, tuple[tuple[str, ...], ...]]:
    """name -> subsystems, each checked against the system (model.partition: names, cover, measurements)."""
    from .partition import partition_states

    if not isinstance(table, Mapping):
        raise SystemSpecError(f"{source}: decompositions must be a table of name = [[states], ...], got {_short(table)}")
    out = {}
    for dname, subsystems in table.items():
        if not isinstance(subsystems, list) or not subsystems or not all(
                isinstance(s, list) and all(isinstance(x, str) for x in s) for s in subsystems):
            raise SystemSpecError(f"{source}: decompositions.{dname} must be a list of state-name lists, "
                               f"got {_short(subsystems)}")
        try:
            partition_states(linear, subsystems)
        except InputError as exc:
            raise SystemSpecError(f"{source}: decompositions.{dname}: {exc}") from None
        out[str(dname)] = tuple(tuple(s) for s in subsystems)
    return out


def load_problem(scenario: str = "paper", system: str | None = None):
    """The run's problem: ``system`` (a GeneralSystem) when given, else the alignment scenario."""
    if system is not None:
        return load_system(system)
    from .scenario import load_scenario

    return load_scenario(scenario)
