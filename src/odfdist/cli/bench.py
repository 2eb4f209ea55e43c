"""``bench``: gain-synthesis speed, with the subsystem services as the workers."""

from __future__ import annotations

from .common import (
    Formatter,
    UsageError,
    add_system_option,
    dumps,
    emit,
    fmt,
    output_dir,
    progress_bar,
)


def parse_sizes(text: str) -> list[int]:
    try:
        sizes = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UsageError(f"--sizes: {text!r} is not a comma-separated list of integers") from None
    if not sizes:
        raise UsageError(f"--sizes: {text!r} holds no size")
    return sizes


def cmd_bench(args) -> int:
    from ..bench.synthesis import run_bench, speedup_figure

    sizes = parse_sizes(args.sizes)
    if args.subsystems < 2:
        raise UsageError(f"--subsystems: {args.subsystems} must be >= 2")
    if args.repeats < 1:
        raise UsageError(f"--repeats: {args.repeats} must be >= 1")
    out = output_dir(args.out)
    summary = run_bench(sizes, args.subsystems, args.repeats, progress=progress_bar("bench"),
                        zenoh_mode=args.zenoh_mode, tuned=not args.untuned, system=args.system)
    figure = speedup_figure(summary, out / "speedup.png")
    summary["figure"] = str(figure)
    (out / "bench.json").write_text(dumps(summary))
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
                     f"{r['parallel_efficiency']:>8.2f}{r['suboptimality']:>9.4f}"
                     f"{fmt(r['ordinary_suboptimality'], '>10.4f', '         -')}"
                     f"{r['time_varying_step_speedup_critical']:>9.1f}")
    lines += ["", f"wrote {out / 'bench.json'} and {figure}"]
    emit(args, summary, "\n".join(lines))
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("bench", formatter_class=Formatter,
                       help="gain-synthesis speed: non-decomposed against sequential and parallel ODF",
                       description="Times the steady-state gain synthesis of the non-decomposed filter against the "
                                   "sequential and the parallel ODF (one subsystem service per subsystem over "
                                   "Zenoh, as in a run's gain phase), on the INS model and an oscillator-chain family; with the cubic-cost "
                                   "model, the suboptimality of each decomposed gain and the time-varying step "
                                   "cost.  See docs/benchmarks.md.")
    p.add_argument("--sizes", default="50,100,200,400,800", help="chain sizes n (even), comma-separated")
    p.add_argument("--subsystems", type=int, default=8, help="K subsystems for the chain")
    add_system_option(p)
    p.add_argument("--repeats", type=int, default=5, help="timed runs of each path (after 2 untimed ones)")
    p.add_argument("--out", default="out/bench", help="where bench.json and speedup.png go")
    p.add_argument("--zenoh-mode", choices=["peer", "client"], default=None, help="the workers' Zenoh mode")
    p.add_argument("--untuned", action="store_true",
                   help="leave out the process settings of runtime/services/tuning.py (for comparison)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_bench)
