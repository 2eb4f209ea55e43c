"""``launch``'s report as text: the check, the latency, the traffic, the speedup and where the
step's CPU went, an IMU run's attitude (``--json`` prints the report itself)."""

from __future__ import annotations

from .common import fmt, warn


def launch_summary(report: dict) -> str:
    """The text launch prints for a report."""
    if report.get("kind") == "motion":
        return motion_summary(report)
    lat = report["latency_ms"]
    where = f"logs and report kept in {report['log_dir']}" if report["log_dir"] else \
        "logs removed (a temporary folder; --log-dir DIR keeps them)"
    lines = [
        f"distributed ODF run {report['run_id']}: {report['steps']} steps at {report['rate_hz']:g} Hz "
        f"({report['steps'] / report['rate_hz']:g} s of data), {report['mode']} gains"
        + (f" ({report.get('design', 'paper')} design)" if report["mode"] == "fixed" else "") + ", "
        f"{len(report['subsystems'])} subsystem processes ({report['wall_s']:.1f} s)",
        f"contracted distributed estimate vs the centralized filter on the same measurements: largest difference "
        f"{fmt(report['max_rel_diff'], '.3g')} of the estimate's size ({fmt(report['max_abs_diff'], '.3g')} in "
        "scaled units, each state divided by its initial 1 sigma)",
        f"per-step latency (measurement published to contracted estimate): median {fmt(lat['median'], '.3f')} ms, "
        f"p99 {fmt(lat['p99'], '.3f')} ms" + (f" ({report['window']} measurements in flight, so the wait in the queue "
                                              "is included; --window 1 for one step's own)"
                                              if report.get("window", 1) > 1 else "")
        + f"; {report['steps'] / max(report['wall_s'], 1e-9):.0f} steps per second" + latency_parts_text(report),
        f"traffic: {report['messages']} messages in {report['puts']} puts, "
        f"{report['bytes']} bytes ({report['messages_per_step']:.1f} messages, "
        f"{report['puts_per_step']:.1f} puts, {report['bytes_per_step']:.0f} bytes "
        "per step)",
    ]
    if report.get("ended_early"):
        lines.insert(0, f"{report['ended_early']}: the answer below is the alignment of what arrived")
    check = report["check"]
    lines[1 + bool(report.get("ended_early"))] = (f"contracted distributed estimate vs the centralized filter on the same measurements ({check['kind']}, "
                f"{check['steps_checked']} steps checked): largest difference {fmt(report['max_rel_diff'], '.3g')} of "
                f"the estimate's size ({fmt(report['max_abs_diff'], '.3g')} in scaled units, each state divided by its "
                "initial 1 sigma)") if check["steps_checked"] else \
        "contracted distributed estimate not compared with the centralized filter (--check off)"
    lines += speedup_lines(report["speedup"])
    memory = [v for k, v in report["memory_mb"].items() if isinstance(k, int) or str(k).isdigit()]
    now = [v for k, v in report.get("memory_now_mb", {}).items() if (isinstance(k, int) or str(k).isdigit())
           and v is not None]
    if memory:
        lines.append(f"memory (peak resident): subsystems {min(memory):.0f} to {max(memory):.0f} MB each, coordinator "
                     f"{report['memory_mb']['coordinator']:.0f} MB"
                     + (f"; at the end {min(now):.0f} to {max(now):.0f} MB each" if now else ""))
    subs = report["subsystems"]
    for sub in subs if len(subs) <= 4 else subs[:2]:
        what = "gain" if report["mode"] == "fixed" else "set-up"
        gain = "" if sub["gain_time_s"] is None else f", {what} {sub['gain_time_s'] * 1e3:.2f} ms"
        states = sub["states"] if len(sub["states"]) <= 12 else sub["states"][:3] + ["...", sub["states"][-1]]
        lines.append(f"  subsystem {sub['index']}: pid {sub['pid']}{gain}, {len(sub['states'])} states "
                     f"{', '.join(states)}")
    if len(subs) > 4:
        lines.append(f"  ... and {len(subs) - 2} more subsystems (--json for each)")
    if report["restarts"] or report["recoveries"]:
        restarts = ", ".join(f"{name} {count}x" for name, count in report["restarts"].items()) or "none"
        lines.append(f"restarts: {restarts}; paused for " + (", ".join(
            f"{r['service']} {r['paused_s']:.2f} s at step {r['step']}" for r in report["recoveries"]) or "nothing"))
    if sum(report["rejected"].values()):
        lines.append(f"messages rejected: {report['rejected']}")
    if "roll_deg" in report:
        lines[1:1] = alignment_lines(report)
    lines.append(where)
    return "\n".join(lines)


def latency_parts_text(report: dict) -> str:
    """Lock-step: where the step's latency goes (each part's median), else nothing (with measurements
    queued the first part holds their wait)."""
    parts = report.get("latency_parts_ms") or {}
    if report.get("window", 1) != 1 or not all(isinstance(v, float) for v in parts.values()) or len(parts) != 3:
        return ""
    return (f"\n  of it, each part's median: {parts['to_last_estimate']:.3f} ms until the last estimate left its "
            f"subsystem (the measurement's trip and that subsystem's step), {parts['estimate_trip']:.3f} ms that "
            f"estimate's trip to the coordinator's loop, {parts['coordinator']:.3f} ms the coordinator's own work")


def speedup_lines(sp: dict) -> list[str]:
    """The coordinator's speedup report as text: gain synthesis and step, side by side."""
    lines = []
    g, st, cores = sp["gain_synthesis"], sp["step"], sp["cores"]
    if g is not None:
        lines.append(f"gain synthesis: centralized ARE {fmt(g['full_s'], '.4g')} s (its own process, "
                     f"{cores['centralized']} BLAS threads) against the {cores['distributed']['subsystems']} subsystems' "
                     f"own solves: {fmt(g['end_to_end_s'], '.4g')} s end to end (request out to every gain back and "
                     f"contracted), slowest solve {fmt(g['critical_s'], '.4g')} s CPU: speedup "
                     f"{fmt(g['speedup_end_to_end'], '.1f')} end to end, {fmt(g['speedup_critical'], '.1f')} critical path"
                     + ("" if not g.get("suboptimality") or "trace_ratio" not in g["suboptimality"] else
                        f"; the run's {g['design']} gain against the optimal filter: trace ratio "
                        f"{g['suboptimality']['trace_ratio']:.5f}, worst state {g['suboptimality']['worst_state']} "
                        f"{g['suboptimality']['worst_state_ratio']:.4f} (1 sigma, actual)"))
    elif sp.get("gain_synthesis_note"):
        lines.append(f"gain synthesis: {sp['gain_synthesis_note']}")
    lines.append(f"step: centralized {fmt(st['full_ms'], '.4g')} ms ({st['full_what'] or 'not timed'}, "
                 f"{cores['centralized']} BLAS threads; {st['full_steps_timed']} steps timed after the run) against "
                 f"the slowest subsystem's own step arithmetic {fmt(st['critical_ms'], '.4g')} ms (one BLAS thread, "
                 f"timed after the run too, in its CPU time): {fmt(st['speedup_critical'], '.3g')} on the critical path (the cost model "
                 f"(n / n_i)^{st.get('cost_model_power')}: {fmt(st.get('cost_model'), '.3g')})")
    computes = [c for c in st.get("subsystem_compute_ms") or [] if c is not None]
    puts = [c for c in st.get("subsystem_put_ms") or [] if c is not None]
    if computes:
        lines.append(f"  in the run (a subsystem's thread CPU a step, median, slowest): its own step with the "
                     f"encoding {max(computes):.4g} ms, and {fmt(max(puts) if puts else None, '.4g')} ms in "
                     "Zenoh's puts")
    if st.get("verdict"):
        lines.append(f"  {st['verdict']}; what distributing it costs:")
    if st["speedup_latency"] is not None:
        lines.append(f"  latency, lock-step (one measurement's trip to the contracted estimate, median): "
                     f"{fmt(st['latency_ms'], '.4g')} ms: speedup {fmt(st['speedup_latency'], '.3g')}")
    else:
        lines.append(f"  latency: not compared ({st['latency_note']})")
    if st.get("throughput_note"):
        lines.append(f"  throughput: {fmt(st['steps_per_s'], '.4g')} steps per second, {st['throughput_note']}")
    else:
        lines.append(f"  throughput ({st['latency_window']} measurement{'s' if st['latency_window'] > 1 else ''} in "
                     f"flight): {fmt(st['steps_per_s'], '.4g')} steps per second, {fmt(st['wall_per_step_ms'], '.4g')} "
                     f"ms a step: speedup {fmt(st['speedup_throughput'], '.3g')}; the bound on this machine's "
                     f"{cores['machine']} cores from the subsystems' own compute: {fmt(st['compute_bound'], '.3g')}")
    lines += cpu_lines(st, cores["machine"])
    return lines


def cpu_lines(st: dict, cores: int) -> list[str]:
    """Where the step's CPU went, process by process, and the bound it sets (runreport.cpu_fields)."""
    per = st.get("process_cpu_ms") or {}
    if st.get("all_processes_cpu_ms") is None:
        return []
    subsystems = [v for k, v in per.items() if k.startswith("subsystem-")]
    return [f"  CPU a step while stepping (every thread): all processes {st['all_processes_cpu_ms']:.3g} ms "
            f"({fmt(st['cpu_over_full_step'], '.3g')}x the centralized step), the cores "
            f"{fmt(100 * st['cores_busy'] if st['cores_busy'] is not None else None, '.0f')} % busy: coordinator "
            f"{per['coordinator']:.3g} ms, source {per['source']:.3g} ms, subsystems {min(subsystems):.3g} to "
            f"{max(subsystems):.3g} ms each; the bound they set on {cores} cores: {fmt(st['cpu_bound'], '.3g')}"]


def alignment_lines(report: dict) -> list[str]:
    """An IMU run's answer: attitude with its actual 1 sigma, biases, beside the Kalman filter."""
    lines = []
    for label, r in ((f"ODF ({report['gain']}, distributed)", report),
                     ("Kalman filter (same measurements)", report["kalman"])):
        s = r["sigma_deg"]
        lines.append(f"{label}: roll {r['roll_deg']:.4f} +- {s['roll']:.4f}, pitch {r['pitch_deg']:.4f} +- "
                     f"{s['pitch']:.4f}, heading {r['heading_deg']:.3f} +- {s['heading']:.3f} deg (1 sigma, actual)"
                     + ("; error " + ", ".join(f"{v:+.4f}" for v in r["truth_error_deg"].values()) + " deg"
                        if "truth_error_deg" in r else ""))
    g, a = report["gyro_drift_ned_deg_h"], report["accel_bias_ne_ug"]
    lim = report["limits_deg"]
    lines.append(f"gyro drift NED {g[0]:+.5f}, {g[1]:+.5f}, {g[2]:+.5f} deg/h; accel bias NE {a[0]:+.1f}, "
                 f"{a[1]:+.1f} ug; static limits: level {lim['level']:.4f}, heading {lim['heading']:.4f} deg"
                 + ("" if report["gyrocompass"] else " (this grade cannot gyrocompass)"))
    if "figures" in report:   # what the log said (align's lines), and its warnings on stderr
        from .align import noise_line

        lines.extend(noise_line(report).splitlines())
        z = report["zupt_sigma_m_s"]
        lines.append(f"coarse method {report['coarse_method']}; zero-velocity measurement 1 sigma {z['value']:.3g} m/s "
                     f"({z['source']})")
        warn(report.get("warnings", []))
    return lines


# ---------------------------------------------------------------- make-certs


def motion_summary(report: dict) -> str:
    """A moving-base run's text: the attitude with its 1 sigma, the check, where the time went."""
    s, t, rt = report["sigma_deg"], report["timing"], report["timing"]["round_trip_ms"]
    k, ks = report["kalman"], report["kalman"]["sigma_deg"]
    subs = report["subsystems"]
    lines = [
        f"distributed ODF in motion, run {report['run_id']}: {report['steps']} GNSS epochs, {len(subs)} subsystem "
        f"processes, grade {report['grade']} (1 sigma: the actual error covariance of the ODF's gain):",
        f"  roll    {report['roll_deg']:9.4f} deg  +- {s['roll']:.4f}",
        f"  pitch   {report['pitch_deg']:9.4f} deg  +- {s['pitch']:.4f}",
        f"  heading {report['heading_deg']:9.4f} deg  +- {s['heading']:.4f}",
        f"  heading estimated from t = {report['heading_estimated_from_s']:.1f} s; "
        + (f"known to 1 deg from t = {report['heading_known_1deg_s']:.1f} s (consistent)" if report["heading_known_1deg_s"]
           is not None else "not known to 1 deg at the end"),
        f"  Kalman filter (same logs, in process): roll {k['roll_deg']:.4f} +- {ks['roll']:.4f}, pitch "
        f"{k['pitch_deg']:.4f} +- {ks['pitch']:.4f}, heading {k['heading_deg']:.4f} +- {ks['heading']:.4f} deg",
        f"the subsystems' contracted gains vs the expanded system's one recursion in process ({report['steps']} "
        f"epochs): largest difference {fmt(report['gain_max_rel_diff'], '.3g')} of the gain's size; attitude and 1 "
        f"sigma histories {fmt(report['history_max_rel_diff'], '.3g')}",
        f"time: {t['distributed_s']:.2f} s distributed, {t['odf_in_process_s']:.2f} s the ODF in process, "
        f"{t['kalman_in_process_s']:.2f} s the Kalman filter in process (speedup "
        f"{t['speedup_vs_odf_in_process']:.2f}x); an epoch's round trip median {rt['median']:.3f} ms, p99 "
        f"{rt['p99']:.3f} ms; {t['nudges']} nudges, {t['restarts_served']} restarts served",
        f"where it went: the subsystems' arithmetic is {t['odf_arith_ms_per_epoch']:.3f} ms an epoch in one process "
        f"and {fmt(t['slowest_subsystem_ms_per_epoch'], '.3f')} ms for the slowest in its own, so distributing "
        f"saves at most the difference, against one round trip an epoch (the mechanization needs each fix's "
        "correction before the next step: the epochs cannot overlap)",
    ]
    if t.get("paced_by_stream"):
        st = report["stream"]
        lines[7:9] = [
            f"live: {st['aligned_s']:.1f} s of the streams aligned in {t['distributed_s']:.1f} s ({st['ended']}); "
            f"the ODF in process on the recorded spools {t['odf_in_process_s']:.2f} s, the Kalman filter "
            f"{t['kalman_in_process_s']:.2f} s; an epoch's round trip median {rt['median']:.3f} ms",
            f"  IMU: {st['imu']} (on its own stamps)",
            f"  GNSS: {st['gnss']}" + (f", {st['late_fixes']} late (left out)" if st["late_fixes"] else ""),
            f"  spools: {', '.join(st['spools'])} (align STREAM.csv --gnss STREAM.gnss.csv aligns them again)"]
    if "truth_error_deg" in report:
        e = report["truth_error_deg"]
        lines.insert(6, f"  error against truth: roll {e['roll']:.4f}, pitch {e['pitch']:.4f}, heading "
                        f"{e['heading']:.4f} deg")
    if report.get("restarts"):
        lines.append("restarts: " + ", ".join(f"{name} {count}x" for name, count in report["restarts"].items())
                     + " (each sent its own covariance again with the epoch it missed)")
    for sub in subs:
        cpu = sub["epoch_cpu_ms_median"]
        lines.append(f"  subsystem {sub['index']}: pid {sub['pid']}, {len(sub['states'])} states, "
                     f"{fmt(cpu, '.3f')} ms CPU an epoch (median)")
    where = f"logs and report kept in {report['log_dir']}" if report.get("log_dir") else \
        "logs removed (a temporary folder; --log-dir DIR keeps them)"
    warn(report.get("warnings", []))
    return "\n".join(lines + [where])
