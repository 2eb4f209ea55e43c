"""``analyze``, ``sweep``, ``gains`` and ``claims``: the model and the paper's conditions and gains."""

from __future__ import annotations

import math
import time

from ..model.alignment import PARAMETER_NAMES, STATE_DESCRIPTION, state_units
from ..model.general import GeneralSystem
from ..model.scenario import Scenario
from .common import (
    STATES_HELP,
    Formatter,
    UsageError,
    add_design_option,
    add_scenario_options,
    emit,
    fmt,
    progress_bar,
    scenario_from_args,
    yes_no,
)


# ---------------------------------------------------------------- analyze
def cmd_analyze(args) -> int:
    from ..analysis.report import analyze_scenario

    scenario = scenario_from_args(args)
    if isinstance(scenario, GeneralSystem):
        return analyze_general_system(args, scenario)
    report = analyze_scenario(scenario)
    are = report["stabilizing_are"]
    lines = [
        f"scenario {scenario.name}, lat {scenario.lat_deg} deg, poles "
        + ", ".join(f"{k}={v}" for k, v in report["parameters"].items()),
        "",
        f"{'system':<44}{'observable':>11}{'rank':>8}{'ARE':>6}",
        f"{'full':<44}{yes_no(report['full']['observable']):>11}{report['full']['rank']:>5}/{report['full']['n']}"
        f"{yes_no(are['exists']):>6}",
    ]
    reasons = [] if are["exists"] else [are["reason"]]
    for name, dec in report["decompositions"].items():
        for i, sub in enumerate(dec["subsystems"]):
            label = f"{name} {i + 1}: {len(sub['states'])} states, z={','.join(sub['measurements'])}"
            lines.append(f"{label:<44}{yes_no(sub['observable']):>11}{sub['rank']:>5}/{sub['n']}"
                         f"{yes_no(sub['stabilizing_are']['exists']):>6}")
            if not sub["stabilizing_are"]["exists"]:
                reasons.append(f"{name}: {sub['stabilizing_are']['reason']}")
    pbh = report["full"]["pbh"]
    lines += [
        "",
        f"numeric PBH (scaled): {'observable' if pbh['observable'] else 'rank deficient'}, "
        f"smallest relative singular value {pbh['min_relative_singular_value']:.3g}",
        f"controllable (A, G Q^1/2): {yes_no(report['controllable'])} "
        f"(rank {report['controllability']['rank']}/{report['controllability']['n']})",
        "unobservable directions: " + ("none" if not report["unobservable"] else "; ".join(
            " + ".join(f"{c:.4g} {s}" for s, c in d.items()) for d in report["unobservable"])),
        f"paper says: full {yes_no(report['paper']['full'])}, Gamma (ordinary) {yes_no(report['paper']['gamma'])}, "
        f"Pi (overlapping) {yes_no(report['paper']['pi'])}",
    ]
    if reasons:
        lines += ["", "no stabilizing ARE solution (ARE column NO):"] + [f"  {r}" for r in reasons]
    emit(args, report, "\n".join(lines))
    return 0


def analyze_general_system(args, problem: GeneralSystem) -> int:
    from ..analysis.report import PBH_MAX_STATES, analyze_general

    report = analyze_general(problem)

    def pbh(r):
        return "-" if r is None else yes_no(r["observable"])

    full = report["full"]
    lines = [f"system {problem.name}: n = {report['n']} states, m = {report['m']} measurements, "
             f"p = {report['p']} noises", "",
             f"{'system':<44}{'states':>7}{'PBH':>6}{'ARE':>6}",
             f"{'full':<44}{report['n']:>7}{pbh(full['pbh']):>6}{yes_no(full['stabilizing_are']['exists']):>6}"]
    reasons = [] if full["stabilizing_are"]["exists"] else [full["stabilizing_are"]["reason"]]
    for name, dec in report["decompositions"].items():
        for i, sub in enumerate(dec["subsystems"]):
            label = f"{name} {i + 1}: {len(sub['measurements'])} measurements"
            lines.append(f"{label:<44}{sub['n']:>7}{pbh(sub['pbh']):>6}{yes_no(sub['stabilizing_are']['exists']):>6}")
            if not sub["stabilizing_are"]["exists"]:
                reasons.append(sub["stabilizing_are"]["reason"])
    lines += ["", f"PBH: numeric observability test of the scaled pair (A, C) ('-': not run above "
                  f"{PBH_MAX_STATES} states); ARE: the filter ARE (eq. 3-12) has a stabilizing solution"]
    if reasons:
        lines += ["", "no stabilizing ARE solution (ARE column NO):"] + [f"  {r}" for r in reasons]
    emit(args, report, "\n".join(lines))
    return 0


# ---------------------------------------------------------------- sweep
def cmd_sweep(args) -> int:
    from ..analysis.sweep import parse_values, sweep

    scenario = scenario_from_args(args)
    values = parse_values(args.values, "--values")
    if args.limit < 0:
        raise UsageError(f"--limit: {args.limit} must be >= 0")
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
def ratio(a: float, b: float) -> float | None:
    """a / b, or None where it is undefined (0 / 0: both filters know the state exactly)."""
    if b == 0:
        return None if a == 0 else float("inf")
    return float(a / b)


GAINS_TABLE_ROWS = 40   # larger systems list the worst states only


def gains_report(scenario: Scenario | GeneralSystem, design: str = "paper") -> dict:
    """The optimal filter and one decomposed filter per named decomposition of the scenario; the
    ``odf`` decomposition's filter has the chosen gain ``design`` (paper, structured, weighted),
    and every design of it is judged side by side under ``designs``.  Another decomposition one of
    whose subsystem AREs has no stabilizing solution is left out, saying why, under ``unsolvable``
    (``odf`` itself, or the full system, unsolvable: the RiccatiError names it)."""
    from ..filters import RiccatiError
    from ..filters.gains import design_filters
    from ..filters.structured import DESIGNS, odf_designs

    if design not in DESIGNS:
        raise UsageError(f"--design: {design!r} is not one of {list(DESIGNS)}")
    system = scenario.system()
    unsolvable: dict[str, str] = {}
    designs = design_filters(system, dict(scenario.decompositions), left_out=unsolvable)
    if "odf" in unsolvable:   # the question this command answers
        raise RiccatiError(unsolvable["odf"])
    optimal = designs["full"]
    odf = odf_designs(system, scenario.decomposition_states("odf"), paper=designs["odf"]) \
        if "odf" in scenario.decompositions else {}
    if odf:
        designs["odf"] = odf[design].filter

    def judged(d) -> dict:
        return {"rms": dict(zip(system.state_names, map(float, d.rms))),
                "rms_ratio": {s: ratio(a, b) for s, a, b in zip(system.state_names, d.rms, optimal.rms)},
                "closed_loop_max_real": d.closed_loop_max_real, "stable": d.stable}

    comparison = {}
    for name, d in odf.items():
        entry = {**judged(d.filter), "synthesis": d.synthesis,
                 "slowest_mode_over_optimal": ratio(d.filter.closed_loop_max_real, optimal.closed_loop_max_real)}
        if d.structured is not None:
            r = d.structured
            entry["convergence"] = {"iterations": r.iterations, "evaluations": r.evaluations,
                                    "converged": r.converged, "message": r.message,
                                    "trace_P_start": r.start_cost, "trace_P": r.cost,
                                    "relative_gradient": r.gradient_norm, "history": r.history}
        if d.row_weights is not None:
            entry["overlap_weights"] = [w.tolist() for w in d.row_weights]
        comparison[name] = entry
    filters = {}
    for name, d in designs.items():
        filters[name] = {
            "K": d.K.tolist(),
            "closed_loop_max_real": d.closed_loop_max_real,
            "stable": d.stable,
            "rms": dict(zip(system.state_names, map(float, d.rms))),
            "rms_ratio": {s: ratio(a, b) for s, a, b in zip(system.state_names, d.rms, optimal.rms)},
            "subsystems": [{"states": list(s.states), "measurements": list(s.measurements),
                            "residual": s.solution.residual, "closed_loop_max_real": s.solution.closed_loop_max_real,
                            "solve_time_s": s.solve_time_s} for s in d.subsystems],
        }
    undefined = [s for s in system.state_names if optimal.rms[system.state_names.index(s)] == 0]
    return {"scenario": scenario.name, "units": scenario.units, "states": list(system.state_names),
            "measurements": list(system.measurement_names), "filters": filters, "design": design,
            "designs": comparison, "unsolvable": unsolvable,
            "undefined": {"rms_ratio": undefined,
                          "why": "the optimal steady-state 1 sigma of these states is 0 (a noiseless random "
                                 "constant is estimated exactly in the limit), so the ratio is 0/0"
                          if undefined else None}}


def naming_latitude(scenario, exc: Exception) -> Exception:
    """An unsolvable ARE of an alignment scenario, with the latitude that set its Earth-rate couplings
    (at the equator Omega sin(lat) vanishes, at a pole Omega cos(lat)): the option a user changes."""
    import math

    lat = getattr(scenario, "lat_deg", None)
    if lat is None:
        return exc
    omega = scenario.earth_rate_rad_s
    return type(exc)(f"{exc}; at --lat-deg {lat:g} the Earth rate couples the attitude errors by Omega sin(lat) = "
                     f"{omega * math.sin(math.radians(lat)):.3g} and Omega cos(lat) = "
                     f"{omega * math.cos(math.radians(lat)):.3g} 1/s")


def cmd_gains(args) -> int:
    from ..filters.riccati import RiccatiError

    scenario = scenario_from_args(args)
    try:
        report = gains_report(scenario, args.design)
    except RiccatiError as exc:
        raise naming_latitude(scenario, exc) from None
    general = isinstance(scenario, GeneralSystem)
    units = {} if general else state_units(report["states"], scenario.units)
    f = report["filters"]
    names = list(f)
    header = f"{'state':<8}{'unit':<9}{'optimal':>11}" + "".join(f"{n:>11}{'ratio':>8}" for n in names[1:])
    what = f"system {scenario.name}" if general else f"scenario {scenario.name} ({scenario.units})"
    lines = [f"steady-state 1-sigma error (actual, Lyapunov), {what}; ratio = 1 sigma / the optimal filter's", "",
             header]
    shown = report["states"]
    if len(shown) > GAINS_TABLE_ROWS:   # a large system: the states where each design is worst
        worst = {s for n in names[1:] for s in sorted(shown, key=lambda s: -(f[n]["rms_ratio"][s] or 0))[:4]}
        shown = [s for s in shown if s in worst]
    for s in shown:
        lines.append(f"{s:<8}{units.get(s, (1, ''))[1]:<9}{f['full']['rms'][s]:>11.4g}" + "".join(
            f"{f[n]['rms'][s]:>11.4g}{fmt(f[n]['rms_ratio'][s], '.4f'):>8}" for n in names[1:]))
    if len(shown) < len(report["states"]):
        lines.append(f"({len(shown)} of {len(report['states'])} states shown: each design's worst; --json for all)")
    lines.append("")
    for name in names:
        lines.append(f"{name:<9} max Re eig(A - K C) = {f[name]['closed_loop_max_real']:.4g} 1/s"
                     f"  ({'stable' if f[name]['stable'] else 'UNSTABLE'})")
    for name, why in report["unsolvable"].items():
        lines.append(f"{name:<9} left out: {why}")
    if report["undefined"]["rms_ratio"]:
        lines += ["", f"ratio undefined for {', '.join(report['undefined']['rms_ratio'])}: {report['undefined']['why']}"]
    lines += design_lines(report, shown)
    if not general:
        lines += ["", "states: " + "; ".join(f"{s} {STATE_DESCRIPTION[s]}" for s in report["states"])]
    emit(args, report, "\n".join(lines))
    return 0


def design_lines(report: dict, shown: list[str]) -> list[str]:
    """The ODF's gain designs side by side: ratios to optimal, slowest mode, synthesis cost."""
    d = report["designs"]
    if not d:
        return []
    names = list(d)
    lines = ["", f"ODF gain designs (--design; 'odf' above is {report['design']}), 1 sigma / the optimal filter's:",
             f"{'state':<8}" + "".join(f"{n:>12}" for n in names)]
    for s in shown:
        lines.append(f"{s:<8}" + "".join(f"{fmt(d[n]['rms_ratio'][s], '.4f'):>12}" for n in names))
    def worst(ratios: dict) -> float:   # over the states where the ratio is defined
        return max((v for v in ratios.values() if v is not None and math.isfinite(v)), default=float("nan"))

    lines.append(f"{'worst':<8}" + "".join(f"{fmt(worst(d[n]['rms_ratio']), '.4f'):>12}" for n in names))
    lines.append(f"{'slowest':<8}" + "".join(f"{d[n]['closed_loop_max_real']:>12.3g}" for n in names)
                 + "   max Re eig(A - K C), 1/s (optimal: "
                 + f"{report['filters']['full']['closed_loop_max_real']:.3g})")
    for n in names:
        syn = d[n]["synthesis"]
        lines.append(f"  {n}: {syn['solved']}; {syn['where']}; {syn['time_s'] * 1e3:.2f} ms")
        if "convergence" in d[n]:
            c = d[n]["convergence"]
            lines.append(f"    tr P {c['trace_P_start']:.6g} -> {c['trace_P']:.6g} in {c['iterations']} iterations "
                         f"({c['message']}; gradient {c['relative_gradient']:.2g} of the start's)")
    return lines


# ---------------------------------------------------------------- claims
def cmd_claims(args) -> int:
    from ..analysis.report import noise_rank_study
    from ..analysis.sweep import parse_values, sweep

    scenario = scenario_from_args(args)
    values = parse_values(args.values, "--values")
    result = sweep(scenario, values, progress=progress_bar("sweep"))
    noise = noise_rank_study(scenario)
    payload = {"values": [str(v) for v in values], "sweep_summary": result["summary"],
               "disagreements": result["disagreements"], "noise_rank": noise}
    s = result["summary"]
    lines = [f"claims 1-2: observability over {s['cases']} pole 5-tuples from {', '.join(map(str, values))}, "
             "computed exactly against the paper's conditions", ""]
    names = {"full": "full vs (4-4)..(4-6)", "ordinary": "ordinary vs Gamma (4-7)", "overlapping": "overlapping vs Pi (4-8)"}
    for key, d in s["disagreements"].items():
        lines.append(f"  {names[key]:<28} {d['total']:>5} disagreements ({d['computed_true_paper_false']} computed "
                     f"observable where the paper says not)")
    lines += [f"  overlapping observable where ordinary is not: {s['overlapping_not_ordinary']}; "
              f"the reverse: {s['ordinary_not_overlapping']}", "",
              "claim 3: which zero-noise sensor sets still give a stabilizing ARE solution", "",
              f"{'q = 0 on':<34}{'rank Q':>7}{'ctrb':>6}{'stabilizing':>13}{'P > 0':>7}"]
    for row in noise:
        lines.append(f"{(','.join(row['q_zero']) or '-'):<34}{row['rank_Q']:>7}{yes_no(row['controllable']):>6}"
                     f"{yes_no(row['stabilizing']):>13}{yes_no(row['positive_definite']):>7}")
    emit(args, payload, "\n".join(lines))
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("analyze", formatter_class=Formatter, epilog=STATES_HELP,
                       help="exact observability, controllability and ARE solvability of the model and its "
                            "decompositions",
                       description="Exact observability (fraction-free elimination) of the full alignment model and "
                                   "of every subsystem of every decomposition the scenario names, unobservable "
                                   "directions by state name, a numeric PBH test, controllability of (A, G Q^1/2), "
                                   "whether each filter ARE (eq. 3-12) has a stabilizing solution (and if not, "
                                   "which modes are to blame), and what the paper's conditions (4-4)..(4-8) say.")
    add_scenario_options(p)
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("sweep", formatter_class=Formatter,
                       help="observability over a grid of sensor poles, against the paper's conditions",
                       description="Every 5-tuple (aN, aE, bN, bE, bD) of the given poles, observability computed "
                                   "exactly for the full system and both decompositions, beside the paper's "
                                   "conditions (4-4)..(4-8), with every disagreement.")
    add_scenario_options(p, sensors=False, general=False)
    p.add_argument("--values", default="0,-1/2,-1/3", help="comma-separated poles, 1/s, exact (e.g. -1/20)")
    p.add_argument("--limit", type=int, default=40, help="disagreements listed in the table")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("gains", formatter_class=Formatter, epilog=STATES_HELP,
                       help="steady-state gains and actual error of the optimal and the decomposed filters",
                       description="The steady-state gains of the non-decomposed (optimal) filter and of the "
                                   "decomposed filter of every decomposition the scenario names (ordinary, ODF, "
                                   "...), each judged on the full system by its actual steady-state 1-sigma error "
                                   "(a Lyapunov equation), state by state against the optimal, and the slowest "
                                   "closed-loop mode.")
    add_scenario_options(p)
    p.add_argument("--units", choices=["ft", "si"], default=None,
                   help="convert the scenario's length unit (default: the scenario's own)")
    add_design_option(p)
    p.set_defaults(func=cmd_gains)

    p = sub.add_parser("claims", formatter_class=Formatter,
                       help="the sweep and the noise-rank study behind docs/paper-claims.md",
                       description="The paper's claims 1-3 recomputed: the observability sweep against conditions "
                                   "(4-4)..(4-8), and which sensors may be noiseless with a stabilizing ARE "
                                   "solution still existing.")
    add_scenario_options(p, general=False)
    p.add_argument("--values", default="0,-1/20,-1/30,-1/2", help="poles for the sweep, 1/s, exact")
    p.set_defaults(func=cmd_claims)

