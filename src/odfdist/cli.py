"""The ``odfdist`` command line.

Each command prints a readable table by default and a JSON object with ``--json``.
Bad arguments exit with status 2 and a message naming the argument and the value.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Sequence

from .model.alignment import PARAMETER_NAMES, SENSOR_STATES
from .model.scenario import Scenario, ScenarioError, load_scenario


class UsageError(ValueError):
    """A command-line argument is invalid."""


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


def scenario_from_args(args) -> Scenario:
    scenario = load_scenario(args.scenario)
    if getattr(args, "units", None):
        scenario = scenario.converted(args.units)
    if getattr(args, "lat_deg", None) is not None:
        from dataclasses import replace
        from .model.earth import check_latitude
        scenario = replace(scenario, lat_deg=check_latitude(args.lat_deg))
    if getattr(args, "sensors", None):
        scenario = scenario.with_parameters(**parse_assignments(args.sensors, PARAMETER_NAMES, "--sensors"))
    if getattr(args, "q", None):
        q = {}
        for key, value in parse_assignments(args.q, SENSOR_STATES, "--q").items():
            try:
                q[key] = float(value)
            except ValueError:
                raise UsageError(f"--q: {key}={value!r} is not a number") from None
            if not q[key] >= 0:
                raise UsageError(f"--q: {key}={value!r} must be >= 0")
        scenario = scenario.with_noise(**q)
    return scenario


def emit(args, payload: dict, table: str) -> None:
    if args.json:
        json.dump(payload, sys.stdout, indent=2, default=float)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(table.rstrip() + "\n")


def progress_bar(label: str):
    """A progress callback writing a bar to stderr when it is a terminal."""
    if not sys.stderr.isatty():
        return None
    start = time.perf_counter()

    def update(done: int, total: int) -> None:
        if done != total and done % max(1, total // 100):
            return
        width = 30
        filled = int(width * done / total)
        elapsed = time.perf_counter() - start
        sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total} {elapsed:5.1f} s")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return update


def yes_no(flag: bool) -> str:
    return "yes" if flag else "NO"


# ---------------------------------------------------------------- analyze
def cmd_analyze(args) -> int:
    from .analysis.report import analyze_scenario

    scenario = scenario_from_args(args)
    report = analyze_scenario(scenario)
    lines = [
        f"scenario {scenario.name}, lat {scenario.lat_deg} deg, poles "
        + ", ".join(f"{k}={v}" for k, v in report["parameters"].items()),
        "",
        f"{'system':<34}{'observable':>11}{'rank':>8}",
        f"{'full':<34}{yes_no(report['full']['observable']):>11}{report['full']['rank']:>5}/{report['full']['n']}",
    ]
    for key in ("ordinary", "overlapping"):
        for i, sub in enumerate(report[key]["subsystems"]):
            label = f"{key} {i + 1}: {len(sub['states'])} states, z={','.join(sub['measurements'])}"
            lines.append(f"{label:<34}{yes_no(sub['observable']):>11}{sub['rank']:>5}/{sub['n']}")
    pbh = report["full"]["pbh"]
    lines += [
        "",
        f"numeric PBH (scaled): {'observable' if pbh['observable'] else 'rank deficient'}, "
        f"smallest relative singular value {pbh['min_relative_singular_value']:.3g}",
        f"controllable (A, G Q^1/2): {yes_no(report['controllable'])} "
        f"(rank {report['controllability']['rank']}/{report['controllability']['n']})",
        f"stabilizing ARE solution: {yes_no(report['stabilizing_are']['exists'])}",
        "unobservable directions: " + ("none" if not report["unobservable"] else "; ".join(
            " + ".join(f"{c:.4g} {s}" for s, c in d.items()) for d in report["unobservable"])),
        f"paper says: full {yes_no(report['paper']['full'])}, Gamma (ordinary) {yes_no(report['paper']['gamma'])}, "
        f"Pi (overlapping) {yes_no(report['paper']['pi'])}",
    ]
    emit(args, report, "\n".join(lines))
    return 0


# ---------------------------------------------------------------- sweep
def cmd_sweep(args) -> int:
    from .analysis.sweep import parse_values, sweep

    scenario = scenario_from_args(args)
    try:
        values = parse_values(args.values)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    t0 = time.perf_counter()
    result = sweep(scenario, values, progress=progress_bar("sweep"))
    result["summary"]["elapsed_s"] = time.perf_counter() - t0
    if args.json:
        emit(args, result, "")
        return 0
    s = result["summary"]
    lines = [f"{s['cases']} cases over values {', '.join(str(v) for v in values)} ({s['elapsed_s']:.2f} s)", ""]
    lines.append(f"{'computed vs paper':<28}{'disagree':>9}{'comp yes/paper no':>19}{'comp no/paper yes':>19}")
    names = {"full": "full vs (4-4)..(4-6)", "ordinary": "ordinary vs Gamma (4-7)", "overlapping": "overlapping vs Pi (4-8)"}
    for key, d in s["disagreements"].items():
        lines.append(f"{names[key]:<28}{d['total']:>9}{d['computed_true_paper_false']:>19}{d['computed_false_paper_true']:>19}")
    lines.append("")
    lines.append(f"cases with ordinary observable but overlapping not: {s['ordinary_not_overlapping']}")
    lines.append(f"cases with overlapping observable but ordinary not: {s['overlapping_not_ordinary']}")
    if result["disagreements"]:
        lines += ["", "disagreements (the computation stands):",
                  f"{'aN':>6}{'aE':>6}{'bN':>6}{'bE':>6}{'bD':>6}  which: computed/paper"]
        for d in result["disagreements"][: args.limit]:
            pairs = {"full": "paper_full", "ordinary": "paper_gamma", "overlapping": "paper_pi"}
            which = ", ".join(f"{w} {yes_no(d[w])}/{yes_no(d[pairs[w]])}" for w in d["which"])
            lines.append("".join(f"{d[k]:>6}" for k in PARAMETER_NAMES) + "  " + which)
        if len(result["disagreements"]) > args.limit:
            lines.append(f"... {len(result['disagreements']) - args.limit} more (--limit, or --json for all)")
    emit(args, result, "\n".join(lines))
    return 0


# ---------------------------------------------------------------- gains
def gains_report(scenario: Scenario) -> dict:
    from .filters.gains import design_filters, rms_ratios

    system = scenario.system()
    designs = design_filters(system, {"ordinary": scenario.decomposition_states("ordinary"),
                                      "odf": scenario.decomposition_states("odf")})
    optimal = designs["full"]
    filters = {}
    for name, d in designs.items():
        filters[name] = {
            "K": d.K.tolist(),
            "closed_loop_max_real": d.closed_loop_max_real,
            "stable": d.stable,
            "rms": dict(zip(system.state_names, map(float, d.rms))),
            "rms_ratio": rms_ratios(d, optimal),
            "subsystems": [{"states": list(s.states), "measurements": list(s.measurements),
                            "residual": s.solution.residual, "closed_loop_max_real": s.solution.closed_loop_max_real,
                            "solve_time_s": s.solve_time_s} for s in d.subsystems],
        }
    return {"scenario": scenario.name, "units": scenario.units, "states": list(system.state_names),
            "measurements": list(system.measurement_names), "filters": filters}


def cmd_gains(args) -> int:
    from .model.alignment import STATE_UNIT_KIND
    from .model.units import LENGTH_UNIT_LABEL

    scenario = scenario_from_args(args)
    report = gains_report(scenario)
    L = LENGTH_UNIT_LABEL[scenario.units]
    unit = {"velocity": f"{L}/s", "angle": "rad", "accel": f"{L}/s^2", "rate": "rad/s"}
    f = report["filters"]
    lines = [f"steady-state 1-sigma error, scenario {scenario.name} ({scenario.units})", "",
             f"{'state':<8}{'unit':<9}{'optimal':>12}{'ordinary':>12}{'ratio':>8}{'ODF':>12}{'ratio':>8}"]
    for s in report["states"]:
        lines.append(f"{s:<8}{unit[STATE_UNIT_KIND[s]]:<9}{f['full']['rms'][s]:>12.4g}"
                     f"{f['ordinary']['rms'][s]:>12.4g}{f['ordinary']['rms_ratio'][s]:>8.4f}"
                     f"{f['odf']['rms'][s]:>12.4g}{f['odf']['rms_ratio'][s]:>8.4f}")
    lines.append("")
    for name in ("full", "ordinary", "odf"):
        lines.append(f"{name:<9} max Re eig(A - K C) = {f[name]['closed_loop_max_real']:.4g} 1/s"
                     f"  ({'stable' if f[name]['stable'] else 'UNSTABLE'})")
    emit(args, report, "\n".join(lines))
    return 0


# ---------------------------------------------------------------- claims
def cmd_claims(args) -> int:
    from .analysis.report import noise_rank_study
    from .analysis.sweep import parse_values, sweep

    scenario = scenario_from_args(args)
    values = parse_values(args.values)
    result = sweep(scenario, values, progress=progress_bar("sweep"))
    noise = noise_rank_study(scenario)
    payload = {"values": [str(v) for v in values], "sweep_summary": result["summary"],
               "disagreements": result["disagreements"], "noise_rank": noise}
    lines = ["claim 3: which zero-noise sensor sets still give a stabilizing ARE solution", "",
             f"{'q = 0 on':<34}{'rank Q':>7}{'ctrb':>6}{'stabilizing':>13}{'P > 0':>7}"]
    for row in noise:
        lines.append(f"{(','.join(row['q_zero']) or '-'):<34}{row['rank_Q']:>7}{yes_no(row['controllable']):>6}"
                     f"{yes_no(row['stabilizing']):>13}{yes_no(row['positive_definite']):>7}")
    emit(args, payload, "\n".join(lines))
    return 0


# ---------------------------------------------------------------- simulate
def cmd_simulate(args) -> int:
    from pathlib import Path

    from .simulation.figures import nees_figure, paper_figures, rms_figure, save_histories
    from .simulation.montecarlo import check_run_arguments, run_monte_carlo, summarize

    scenario = scenario_from_args(args)
    try:
        check_run_arguments(args.duration_s, args.rate_hz, args.runs)
    except ValueError as exc:
        raise UsageError(str(exc).replace("duration_s", "--duration-s").replace("rate_hz", "--rate-hz")
                         .replace("runs:", "--runs:")) from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {args.out!r} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    result = run_monte_carlo(scenario, args.duration_s, args.rate_hz, args.runs, args.seed,
                             progress=progress_bar("monte carlo"))
    elapsed = time.perf_counter() - t0
    summary = summarize(result)
    summary["elapsed_s"] = elapsed
    files = [*paper_figures(result, out), rms_figure(result, out), nees_figure(result, out), save_histories(result, out)]
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    summary["files"] = [str(p) for p in files] + [str(out / "summary.json")]
    states = summary["states"]
    lines = [f"{args.runs} runs, {args.duration_s:g} s at {args.rate_hz:g} Hz, seed {args.seed} ({elapsed:.1f} s)", "",
             "final RMS / optimal (time-varying Kalman filter) RMS:",
             f"{'filter':<16}" + "".join(f"{s:>8}" for s in states)]
    for name, entry in summary["filters"].items():
        lines.append(f"{name:<16}" + "".join(f"{entry['mc_ratio_to_optimal'][s]:>8.3f}" for s in states))
    nees = summary["nees"]
    lines += ["", f"NEES of the Kalman filter inside its 95% bounds at {100 * nees['fraction_inside']:.1f}% of steps",
              f"wrote {len(summary['files'])} files to {out}"]
    emit(args, summary, "\n".join(lines))
    return 0


# ---------------------------------------------------------------- distributed services
def decomposition_for(args) -> str:
    """--subsystems K picks the scenario's overlapping decomposition with K subsystems."""
    if getattr(args, "subsystems", None) is None:
        return args.decomposition
    scenario = load_scenario(args.scenario)
    k = args.subsystems
    for name in (args.decomposition, f"odf{k}"):
        if name in scenario.decompositions and len(scenario.decompositions[name]) == k:
            return name
    options = {n: len(d) for n, d in scenario.decompositions.items()}
    raise UsageError(f"--subsystems: scenario {scenario.name!r} has no overlapping decomposition with {k} "
                     f"subsystems; decompositions and their sizes: {options}")


def run_service(args) -> int:
    from .decomposition.overlapping import DecompositionError
    from .filters.riccati import RiccatiError
    from .runtime.service import ServiceError
    from .runtime.wire import WireError

    module = {"router": "router", "source": "source", "subsystem": "subsystem", "coordinator": "coordinator",
              "gain-worker": "gainworker"}[args.command]
    import importlib

    try:
        if args.command != "router":
            from .runtime.keys import check_run_id
            check_run_id(args.run_id)
        return importlib.import_module(f".runtime.{module}", __package__).main(args)
    except (ServiceError, RiccatiError, DecompositionError, WireError, ScenarioError, ValueError) as exc:
        print(f"odfdist {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        import zenoh

        if isinstance(exc, zenoh.ZError):
            endpoint = getattr(args, "connect", None) or getattr(args, "listen", None)
            print(f"odfdist {args.command}: error: Zenoh session failed (endpoints {endpoint!r}): {exc}",
                  file=sys.stderr)
            return 1
        raise


def cmd_launch(args) -> int:
    from .runtime.launch import LaunchError, launch
    from .simulation.montecarlo import check_run_arguments

    args.decomposition = decomposition_for(args)
    try:
        check_run_arguments(args.duration_s, args.rate_hz, 1)
    except ValueError as exc:
        raise UsageError(str(exc).replace("duration_s", "--duration-s").replace("rate_hz", "--rate-hz")) from None
    try:
        report = launch(args)
    except LaunchError as exc:
        print(f"odfdist launch: error: {exc}", file=sys.stderr)
        return 1
    lat = report["latency_ms"]
    lines = [
        f"distributed ODF run {report['run_id']}: {report['steps']} steps at {report['rate_hz']:g} Hz, "
        f"mode {report['mode']}, {len(report['subsystems'])} subsystems ({report['wall_s']:.1f} s)",
        f"contracted vs centralized: max abs diff {report['max_abs_diff']:.3g} (scaled units), "
        f"max rel diff {report['max_rel_diff']:.3g}",
        f"per-step latency: median {lat['median']:.3f} ms, p99 {lat['p99']:.3f} ms",
        f"traffic: {report['messages']} messages, {report['bytes']} bytes "
        f"({report['messages_per_step']:.1f} messages, {report['bytes_per_step']:.0f} bytes per step)",
    ]
    for sub in report["subsystems"]:
        lines.append(f"  subsystem {sub['index']}: pid {sub['pid']}, gain {sub['gain_time_s'] * 1e3:.2f} ms, "
                     f"states {', '.join(sub['states'])}")
    emit(args, report, "\n".join(lines))
    return 0


# ---------------------------------------------------------------- bench
def parse_sizes(text: str) -> list[int]:
    try:
        sizes = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UsageError(f"--sizes: {text!r} is not a comma-separated list of integers") from None
    if not sizes:
        raise UsageError(f"--sizes: {text!r} holds no size")
    return sizes


def cmd_bench(args) -> int:
    from pathlib import Path

    from .runtime.bench import run_bench, speedup_figure

    sizes = parse_sizes(args.sizes)
    if args.subsystems < 2:
        raise UsageError(f"--subsystems: {args.subsystems} must be >= 2")
    if args.repeats < 1:
        raise UsageError(f"--repeats: {args.repeats} must be >= 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        summary = run_bench(sizes, args.subsystems, args.repeats, progress=progress_bar("bench"),
                            zenoh_mode=args.zenoh_mode, tuned=not args.untuned)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except RuntimeError as exc:
        print(f"odfdist bench: error: {exc}", file=sys.stderr)
        return 1
    figure = speedup_figure(summary, out / "speedup.png")
    summary["figure"] = str(figure)
    (out / "bench.json").write_text(json.dumps(summary, indent=2, default=float))
    ins = summary["ins"]
    lines = [
        f"gain synthesis, medians of {args.repeats} repeats, {summary['cores']} cores; "
        f"worker start-up {summary['startup_s']['median']:.2f} s (excluded)",
        "",
        "INS model (n = 10, ODF subsystems of 7 and 6 states):",
        f"  non-decomposed ARE        {ins['full_s'] * 1e6:9.1f} us   (scipy solve_continuous_are "
        f"{ins['full_scipy_s'] * 1e6:.1f} us: lean is {ins['lean_speedup_over_scipy']:.1f}x faster)",
        f"  ODF sequential            {ins['odf_sequential_s'] * 1e6:9.1f} us",
        f"  ODF parallel, critical    {ins['odf_parallel_critical_s'] * 1e6:9.1f} us   speedup "
        f"{ins['speedup_critical']:.2f} (cubic model {ins['cubic_model']:.2f})",
        f"  ODF parallel, end to end  {ins['odf_parallel_end_to_end_s'] * 1e6:9.1f} us   speedup "
        f"{ins['speedup_end_to_end']:.2f}",
        f"  non-decomposed, in worker {ins['full_in_worker_s'] * 1e6:9.1f} us   against the critical path: "
        f"{ins['speedup_critical_in_workers']:.2f} (both solved in a worker that waited for the request)",
        f"  slowest subsystem, warm   {ins['odf_critical_warm_s'] * 1e6:9.1f} us   speedup "
        f"{ins['speedup_critical_warm']:.2f} (each solve timed back to back in one process, as the full one)",
        "",
        f"{'n':>5}{'K':>3}{'full s':>10}{'ODF seq s':>11}{'ODF par s':>11}{'speedup':>9}{'critical':>10}"
        f"{'cubic':>8}{'effic.':>8}{'subopt':>9}{'ord. sub':>10}{'tv step':>9}",
    ]
    for r in summary["scaling"]:
        lines.append(f"{r['n']:>5}{r['k']:>3}{r['full_s']:>10.4f}{r['odf_sequential_s']:>11.4f}{r['odf_parallel_s']:>11.4f}"
                     f"{r['speedup']:>9.1f}{r['speedup_critical']:>10.1f}{r['cubic_model_critical']:>8.0f}"
                     f"{r['parallel_efficiency']:>8.2f}{r['suboptimality']:>9.4f}{r['ordinary_suboptimality']:>10.4f}"
                     f"{r['time_varying_step_speedup_critical']:>9.1f}")
    lines += ["", f"wrote {out / 'bench.json'} and {figure}"]
    emit(args, summary, "\n".join(lines))
    return 0


def cmd_make_certs(args) -> int:
    from pathlib import Path

    from .runtime.security import make_test_pki, secure_configs
    from .runtime.zconfig import check_endpoints

    check_endpoints("--listen", [args.listen])
    check_endpoints("--connect", [args.connect])
    out = Path(args.out)
    try:
        make_test_pki(out, args.host or ["localhost", "127.0.0.1"])
        secure_configs(out, args.run_id, args.listen, args.connect)
    except RuntimeError as exc:
        print(f"odfdist make-certs: error: {exc}", file=sys.stderr)
        return 1
    payload = {"dir": str(out), "files": sorted(p.name for p in out.iterdir())}
    emit(args, payload, f"wrote {', '.join(payload['files'])} to {out}\n"
         f"router:   odfdist router --zenoh-config {out / 'router.json5'}\n"
         f"services: --zenoh-config {out / 'service.json5'} --zenoh-mode client")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="odfdist", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p, sensors=True):
        p.add_argument("--scenario", default="paper", help="built-in scenario name or TOML file (default: paper)")
        p.add_argument("--json", action="store_true", help="print JSON instead of a table")
        p.add_argument("--lat-deg", type=float, default=None, help="override the scenario's latitude, deg")
        if sensors:
            p.add_argument("--sensors", default=None,
                           help="sensor poles by the paper's names, e.g. aN=-1/20,aE=-1/20,bN=0,bE=-1/30,bD=0 (1/s)")
            p.add_argument("--q", default=None, help="noise intensities by sensor state, e.g. epsN=0,epsD=1e-16")

    p = sub.add_parser("analyze", help="exact observability/controllability of the model and both decompositions")
    common(p)
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("sweep", help="observability over a grid of sensor poles, against the paper's conditions")
    common(p, sensors=False)
    p.add_argument("--values", default="0,-1/2,-1/3", help="comma-separated poles, exact (default 0,-1/2,-1/3)")
    p.add_argument("--limit", type=int, default=40, help="disagreements listed in the table (default 40)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("gains", help="steady-state gains and actual error of the full, ordinary and ODF filters")
    common(p)
    p.add_argument("--units", choices=["ft", "si"], default=None, help="convert the scenario's length unit")
    p.set_defaults(func=cmd_gains)

    p = sub.add_parser("simulate", help="Monte Carlo of all filters in time, with the paper's figures")
    common(p)
    p.add_argument("--duration-s", type=float, default=900.0, help="simulated time, s (default 900)")
    p.add_argument("--rate-hz", type=float, default=10.0, help="measurement rate, Hz (default 10)")
    p.add_argument("--runs", type=int, default=200, help="Monte Carlo runs (default 200)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--out", default="out/simulate", help="output directory (default out/simulate)")
    p.set_defaults(func=cmd_simulate)

    def service(p, router=False):
        p.add_argument("--zenoh-config", default=None, help="a json5 Zenoh configuration instead of the shipped one")
        p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
        if router:
            p.add_argument("--listen", default=None, help="endpoints to listen on, e.g. tcp/127.0.0.1:7447")
        else:
            p.add_argument("--connect", default=None, help="router endpoints, e.g. tcp/127.0.0.1:7447")
            p.add_argument("--run-id", required=True, help="the run's id (A-Z a-z 0-9 _ -)")
            p.add_argument("--zenoh-mode", choices=["peer", "client"], default=None,
                           help="override the configuration's mode (peer: direct links; client: all via the router)")
            p.add_argument("--config-timeout-s", type=float, default=30.0,
                           help="how long to wait for the coordinator's configuration")

    def run_args(p):
        p.add_argument("--scenario", default="paper", help="built-in scenario name or TOML file (default: paper)")
        p.add_argument("--duration-s", type=float, default=600.0, help="simulated time, s (default 600)")
        p.add_argument("--rate-hz", type=float, default=10.0, help="measurement rate, Hz (default 10)")
        p.add_argument("--mode", choices=["fixed", "time-varying"], default="fixed")
        p.add_argument("--decomposition", default="odf", help="the scenario's decomposition (default odf)")
        p.add_argument("--seed", type=int, default=1)
        p.add_argument("--ready-timeout-s", type=float, default=60.0)
        p.add_argument("--step-timeout-s", type=float, default=10.0)
        p.add_argument("--dashboard", type=int, default=None, metavar="PORT",
                       help="serve the dashboard on this port (0: any free port)")
        p.add_argument("--dashboard-host", default="127.0.0.1", help="dashboard address (0.0.0.0 in a container)")
        p.add_argument("--dashboard-hold-s", type=float, default=0.0,
                       help="keep the dashboard up this long after the run ends")
        p.add_argument("--bench-json", default=None, help="benchmark results to show (default out/bench or docs/bench)")
        p.add_argument("--recover-timeout-s", type=float, default=30.0,
                       help="a lost service pauses the run this long, waiting for it to restart (0: fail at once)")

    p = sub.add_parser("router", help="a Zenoh router (Python session in router mode)")
    service(p, router=True)
    p.set_defaults(func=run_service)
    p = sub.add_parser("source", help="publishes the measurements step by step")
    service(p)
    p.add_argument("--from-file", default=None, help="recorded measurements: an .npz holding z (steps, m)")
    p.add_argument("--speed", type=float, default=0.0,
                   help="pace: times real time (1 = the measurement rate; default 0: as fast as the filters go)")
    p.set_defaults(func=run_service)
    p = sub.add_parser("subsystem", help="one overlapped subsystem filter")
    service(p)
    p.add_argument("--index", type=int, required=True, help="the subsystem, 1 .. K")
    p.set_defaults(func=run_service)
    p = sub.add_parser("coordinator", help="configuration, contraction, centralized comparison, report")
    service(p)
    run_args(p)
    p.add_argument("--report", default=None, help="write the JSON report here (default: stdout)")
    p.add_argument("--state-dir", default=None,
                   help="keep this coordinator's state here every step; a restarted coordinator resumes from it")
    p.set_defaults(func=run_service)

    p = sub.add_parser("make-certs", help="a test CA, router certificate, credentials and TLS/ACL Zenoh configs")
    p.add_argument("out", help="folder to write into")
    p.add_argument("--run-id", required=True, help="the run the access-control list is for")
    p.add_argument("--host", action="append", help="router host name or address (repeat; default localhost, 127.0.0.1)")
    p.add_argument("--listen", default="tls/localhost:7447", help="the router's TLS endpoint")
    p.add_argument("--connect", default="tls/localhost:7447", help="the endpoint the services connect to")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_make_certs)

    p = sub.add_parser("gain-worker", help="solves subsystem gains on request (used by bench)")
    service(p)
    p.add_argument("--index", type=int, required=True)
    p.add_argument("--tuning", choices=["on", "off"], default="on",
                   help="large temporaries on the C heap, SCHED_BATCH for the solving thread (runtime/tuning.py)")
    p.add_argument("--cpu", type=int, default=None, help="run on this CPU only (Linux affinity)")
    p.set_defaults(func=run_service)

    p = sub.add_parser("bench", help="gain-synthesis speed: non-decomposed against sequential and parallel ODF")
    p.add_argument("--sizes", default="50,100,200,400,800", help="chain sizes n (even), comma-separated")
    p.add_argument("--subsystems", type=int, default=8, help="K subsystems for the chain (default 8)")
    p.add_argument("--repeats", type=int, default=5, help="timed runs of each path (after 2 untimed ones)")
    p.add_argument("--out", default="out/bench", help="where bench.json and speedup.png go")
    p.add_argument("--zenoh-mode", choices=["peer", "client"], default=None)
    p.add_argument("--untuned", action="store_true",
                   help="leave out the process settings of runtime/tuning.py (for comparison)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("launch", help="the whole distributed run: router, source, subsystems, coordinator")
    run_args(p)
    p.add_argument("--subsystems", type=int, default=None, help="K: use the scenario's K-subsystem decomposition")
    p.add_argument("--json", action="store_true")
    p.add_argument("--router", default=None, help="use a running router at this endpoint instead of starting one")
    p.add_argument("--service-zenoh-config", default=None,
                   help="Zenoh configuration file for every service (e.g. make-certs' service.json5)")
    p.add_argument("--run-id", default=None)
    p.add_argument("--zenoh-mode", choices=["peer", "client"], default=None,
                   help="services as Zenoh peers (default, direct links) or clients of the router")
    p.add_argument("--log-dir", default=None, help="keep the services' logs here (default: a temporary folder)")
    p.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    p.add_argument("--timeout-s", type=float, default=900.0, help="give up after this long")
    p.add_argument("--speed", type=float, default=0.0,
                   help="source pace in times real time (1 = the measurement rate; default 0: as fast as possible)")
    p.add_argument("--restart", action="store_true",
                   help="restart a source or subsystem that exits; it resumes from the coordinator's checkpoint")
    p.add_argument("--max-restarts", type=int, default=5, help="restarts per service with --restart (default 5)")
    p.set_defaults(func=cmd_launch)

    p = sub.add_parser("claims", help="the sweep and the noise-rank study behind docs/paper-claims.md")
    common(p)
    p.add_argument("--values", default="0,-1/20,-1/30,-1/2", help="poles for the sweep")
    p.set_defaults(func=cmd_claims)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, ScenarioError, ValueError) as exc:
        print(f"odfdist {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
