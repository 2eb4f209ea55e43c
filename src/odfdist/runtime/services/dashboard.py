"""The coordinator's dashboard: a web page with live plots, streamed by server-sent events.

``odfdist coordinator --dashboard PORT`` (and ``odfdist launch --dashboard PORT``) serves

* ``/``         the page (``static/dashboard.html``: its own script and style, nothing from
                the internet);
* ``/events``   server-sent events, 5 per second: the new points since the last event;
* ``/state``    the whole state as JSON (the page loads it first; tests read it);
* ``/bench``    the latest ``odfdist bench`` results (bench.json) and ``/bench.png`` its plot.

The coordinator's main loop records into :class:`DashboardState` (a lock, a few appends per
step); the HTTP server runs in its own threads and only reads.  No Zenoh call is made there.
A moving-base run's coordinator serves its own state and page through the same server
(:mod:`.motiondashboard`, ``static/motion.html``): a state names its page (``PAGE``) and its
snapshots carry the cursor an event stream goes on from (``cursor``, else ``count``).
"""

from __future__ import annotations

import json
import math
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path

from ...errors import InputError

EVENT_PERIOD_S = 0.2
MAX_POINTS = 1500


def finite(values) -> list:
    """Floats for JSON, a NaN or infinite value as None (a browser's JSON.parse takes no NaN)."""
    return [float(v) if math.isfinite(float(v)) else None for v in values]


class DashboardState:
    """What the page shows; every method takes the lock briefly."""

    PAGE = "dashboard.html"   # the page served at / (static/)
    active = True   # the coordinator tracks the exact error covariance for the 1-sigma bands

    def __init__(self, *, run_id: str, mode: str, steps: int, rate_hz: float, state_names, measurement_names,
                 state_units, subsystems, bench_path: Path | None, limits: dict | None = None) -> None:
        """limits : {state: static limit of its 1 sigma} to show beside a plot (an IMU run's attitude, deg)."""
        self.lock = threading.Lock()
        self.every = max(1, steps // MAX_POINTS)
        self.meta = {"run_id": run_id, "mode": mode, "steps": steps, "rate_hz": rate_hz,
                     "states": list(state_names), "measurements": list(measurement_names),
                     "units": dict(state_units), "every": self.every, "limits": dict(limits or {}),
                     "sigma_source": "exact error covariance of the contracted gain (tends to the Lyapunov "
                                     "steady state in fixed mode)"}
        self.series: dict[str, list] = {"t": [], "x": [], "sigma": [], "diff": [], "innovation": []}
        self.subsystems = {name: {"alive": False, "step": 0, "latency_ms": None, "states": list(states)}
                           for name, states in subsystems.items()}
        self.run = {"phase": "waiting", "step": 0, "error": None, "updated": time.time()}
        self.bench_path = bench_path
        self.speedup_report: dict | None = None

    def speedup(self, report: dict) -> None:
        """The coordinator's speedup report (Coordinator.speedup), as far as measured."""
        with self.lock:
            self.speedup_report = json.loads(json.dumps(report, default=float))

    def record_step(self, k: int, x, sigma, diff: float, innovation) -> None:
        with self.lock:
            self.run["step"] = k
            if k % self.every and k != self.meta["steps"]:
                return
            s = self.series
            s["t"].append(k / self.meta["rate_hz"])
            s["x"].append(finite(x))
            s["sigma"].append(finite(sigma))   # NaN where the 1 sigma is not known: null, never NaN in JSON
            s["diff"].append(finite([diff])[0])
            s["innovation"].append(finite(innovation))

    def subsystem(self, name: str, *, alive: bool | None = None, step: int | None = None,
                  latency_ms: float | None = None) -> None:
        with self.lock:
            entry = self.subsystems.setdefault(name, {"alive": False, "step": 0, "latency_ms": None, "states": []})
            if alive is not None:
                entry["alive"] = alive
            if step is not None:
                entry["step"] = step
            if latency_ms is not None:
                entry["latency_ms"] = latency_ms

    def set_phase(self, phase: str, error: str | None = None) -> None:
        with self.lock:
            self.run["phase"] = phase
            if error:
                self.run["error"] = error

    def snapshot(self, since: int = 0) -> dict:
        with self.lock:
            return {"meta": self.meta, "run": dict(self.run, updated=time.time()),
                    "subsystems": json.loads(json.dumps(self.subsystems)), "speedup": self.speedup_report,
                    "since": since, "count": len(self.series["t"]),
                    "series": {k: v[since:] for k, v in self.series.items()}}

    def bench(self) -> dict | None:
        if self.bench_path is None or not self.bench_path.is_file():
            return None
        try:
            data = json.loads(self.bench_path.read_text())
        except ValueError:
            return None
        return {"ins": data.get("ins"), "scaling": data.get("scaling"), "cores": data.get("cores"),
                "path": str(self.bench_path)}


def find_bench(explicit: str | None) -> Path | None:
    """--bench-json, else out/bench/bench.json, else docs/bench/bench.json, relative to the working folder."""
    candidates = [Path(explicit)] if explicit else [Path("out/bench/bench.json"), Path("docs/bench/bench.json")]
    for c in candidates:
        if c.is_file():
            return c
    return Path(explicit) if explicit else None


def make_handler(state, stop: threading.Event):
    """The HTTP handler of ``state`` (a DashboardState, or motiondashboard.MotionDashboardState: its
    PAGE, its snapshot from a cursor, its benchmark), its event streams ending at ``stop``."""
    page = resources.files("odfdist.runtime.services").joinpath(f"static/{state.PAGE}").read_bytes()

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, fmt, *args):  # keep the service log for the run
            pass

        def _send(self, code: int, body: bytes, ctype: str) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self):  # noqa: N802 (http.server's name)
            path = self.path.split("?", 1)[0]
            if path == "/":
                self._send(200, page, "text/html; charset=utf-8")
            elif path == "/state":
                self._send(200, json.dumps(state.snapshot()).encode(), "application/json")
            elif path == "/bench":
                self._send(200, json.dumps(state.bench()).encode(), "application/json")
            elif path == "/bench.png":
                png = state.bench_path.with_name("speedup.png") if state.bench_path else None
                if png is not None and png.is_file():
                    self._send(200, png.read_bytes(), "image/png")
                else:
                    self._send(404, b"no benchmark plot", "text/plain")
            elif path == "/events":
                self.send_response(200)
                self.send_header("Content-Type", "text/event-stream")
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                since = None   # the state's cursor: where the last event ended (None: from the start)
                try:
                    while not stop.is_set():
                        snap = state.snapshot() if since is None else state.snapshot(since)
                        since = snap.get("cursor", snap["count"])
                        self.wfile.write(b"data: " + json.dumps(snap).encode() + b"\n\n")
                        self.wfile.flush()
                        stop.wait(EVENT_PERIOD_S)
                except (BrokenPipeError, ConnectionResetError):
                    return
            else:
                self._send(404, b"not found", "text/plain")

    return Handler


class Dashboard:
    """The HTTP server in daemon threads; ``close()`` stops it."""

    def __init__(self, state: DashboardState, host: str, port: int) -> None:
        self.state = state
        self.stop = threading.Event()
        try:
            self.server = ThreadingHTTPServer((host, port), make_handler(state, self.stop))
        except OSError as exc:
            raise InputError(f"--dashboard: cannot listen on {host}:{port}: {exc}") from None
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, name="dashboard", daemon=True)
        self.thread.start()

    @property
    def port(self) -> int:
        return self.server.server_address[1]

    def close(self) -> None:
        self.stop.set()
        self.server.shutdown()
        self.server.server_close()
