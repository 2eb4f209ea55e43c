"""``simulate``: Monte Carlo of the filters in time, with the paper's figures."""

from __future__ import annotations

import time

from .common import (
    STATES_HELP,
    Formatter,
    add_design_option,
    add_scenario_options,
    dumps,
    emit,
    output_dir,
    progress_bar,
    scenario_from_args,
)


def cmd_simulate(args) -> int:
    from ..model.checks import check_int
    from ..model.setup import check_run_arguments
    from ..simulation.figures import (
        nees_figure,
        paper_figures,
        rms_figure,
        save_histories,
    )
    from ..simulation.montecarlo import run_monte_carlo, summarize

    scenario = scenario_from_args(args)
    check_run_arguments(args.duration_s, args.rate_hz, args.runs,
                        names={"duration_s": "--duration-s", "rate_hz": "--rate-hz", "runs": "--runs"})
    check_int(args.seed, "--seed", minimum=0)
    out = output_dir(args.out)
    t0 = time.perf_counter()
    result = run_monte_carlo(scenario, args.duration_s, args.rate_hz, args.runs, args.seed,
                             progress=progress_bar("monte carlo"), design=args.design)
    elapsed = time.perf_counter() - t0
    summary = summarize(result)
    summary["elapsed_s"] = elapsed
    summary["design"] = args.design
    from ..model.scenario import Scenario

    paper = paper_figures(result, out) if isinstance(scenario, Scenario) else []
    files = [*paper, rms_figure(result, out), nees_figure(result, out), save_histories(result, out)]
    (out / "summary.json").write_text(dumps(summary))
    summary["files"] = [str(p) for p in files] + [str(out / "summary.json")]
    states = summary["states"]
    lines = [f"{args.runs} runs, {args.duration_s:g} s at {args.rate_hz:g} Hz, seed {args.seed} ({elapsed:.1f} s)", "",
             "final RMS / optimal (time-varying Kalman filter) RMS:",
             f"{'filter':<16}" + ("".join(f"{s:>8}" for s in states) if len(states) <= 10 else
                                  f"{'mean':>8}{'max':>8}  (over the {len(states)} states)")]
    for name, entry in summary["filters"].items():
        ratios = [entry["mc_ratio_to_optimal"][s] for s in states]
        lines.append(f"{name:<16}" + ("".join(f"{r:>8.3f}" for r in ratios) if len(states) <= 10 else
                                      f"{sum(ratios) / len(ratios):>8.3f}{max(ratios):>8.3f}"))
    nees = summary["nees"]
    lines += ["", f"NEES of the Kalman filter inside its 95% bounds at {100 * nees['fraction_inside']:.1f}% of steps",
              f"wrote {len(summary['files'])} files to {out}"]
    emit(args, summary, "\n".join(lines))
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("simulate", formatter_class=Formatter, epilog=STATES_HELP,
                       help="Monte Carlo of all filters in time, with the paper's figures",
                       description="Monte Carlo of seven filters on the scenario's truth simulation: fixed-gain "
                                   "full, ordinary and ODF (eq. 3-15 with the steady-state gains), the time-varying "
                                   "Kalman filter and ODF, and the federated filter with and without reset.  Writes "
                                   "the paper's Figs. 5.1 to 5.3, RMS against time beside the exact predicted RMS, "
                                   "NEES, histories.npz and summary.json.")
    add_scenario_options(p)
    add_design_option(p)
    p.add_argument("--duration-s", type=float, default=900.0, help="simulated time, s")
    p.add_argument("--rate-hz", type=float, default=10.0, help="measurement rate, Hz")
    p.add_argument("--runs", type=int, default=200, help="Monte Carlo runs")
    p.add_argument("--seed", type=int, default=1, help="random seed (>= 0)")
    p.add_argument("--out", default="out/simulate", help="output folder (created if needed)")
    p.set_defaults(func=cmd_simulate)
