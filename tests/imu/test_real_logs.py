"""What a recorded log brings that a preset does not: its own noise (Allan deviation), a base that
sways and vibrates, MEMS gyros, and inputs whose physics disagrees with what the user said.

Each test states its reference: a closed form, the simulator's analytic truth (disturbed_readings),
or an independent computation."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from odfdist.cli import main
from odfdist.errors import InputError
from odfdist.imu.align import (
    AlignmentOptions,
    angle_error_deg,
    inspect_log,
    level_alignment,
    prepare_alignment,
    run_filter,
    summarize,
)
from odfdist.imu.allan import axis_noise, measure_noise
from odfdist.imu.coarse import attitude_error, coarse_align, inertial_coarse_align
from odfdist.imu.grade import PRESETS, Grade
from odfdist.imu.gradesource import load_grade
from odfdist.imu.log import ImuLog, Truth, from_frd, to_frd
from odfdist.imu.physics import (
    LogWarning,
    check_gravity,
    check_gyro_magnitude,
    check_latitude_given,
    check_roll,
    find_motion,
)
from odfdist.imu.simulate import (
    Disturbance,
    StationaryTrajectory,
    disturbed_readings,
    simulate_stationary,
    write_log,
)
from odfdist.imu.strapdown import combine, mechanize, sample_increments
from odfdist.model.earth import EARTH_RATE_RAD_S, Place, normal_gravity

NAV, MEMS = PRESETS["navigation"], PRESETS["mems"]
PERFECT = Grade("perfect", 1e-12, 1e-12, 1e-12, 1e-12)
PLACE = StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, 135.0)
SWAY = Disturbance((0.2, 0.3, 0.05), (3.0, 4.0, 6.0), (0.5, 0.3, -1.0), 0.15)
DEG = math.pi / 180


def as_log(sim, source="sim") -> ImuLog:
    t = sim.trajectory
    roll, pitch, heading = sim.truth_euler_deg
    return ImuLog(sim.time_s, sim.gyro, sim.accel, sim.sensor_type, source, "sim",
                  Truth(roll, pitch, heading, t.lat_deg, t.lon_deg, t.height_m))


def options(grade=NAV, **kw) -> AlignmentOptions:
    return AlignmentOptions(PLACE.lat_deg, PLACE.lon_deg, PLACE.height_m, grade, **kw)


# ---------------------------------------------------------------- Allan deviation against closed forms
def test_white_noise_fits_its_density_and_oadev_follows_n_over_root_tau():
    rng = np.random.default_rng(3)
    dt, density = 0.01, 1e-4
    rate = density / np.sqrt(dt) * rng.standard_normal(360_000)
    a = axis_noise("gyro_x", rate, dt)
    assert a.white == pytest.approx(density, rel=0.1)
    # sigma(tau) = N / rt(tau) for white rate noise (IEEE Std 952, table C.1)
    short = a.taus_s < 10
    np.testing.assert_allclose(a.adev[short], density / np.sqrt(a.taus_s[short]), rtol=0.1)
    assert a.resolved and a.terms["white"].tau_range_s[0] == pytest.approx(dt)


def test_rate_random_walk_and_quantization_fit_their_levels():
    rng = np.random.default_rng(4)
    dt, n = 0.01, 360_000
    walk = 1e-5
    rate = np.cumsum(walk * np.sqrt(dt) * rng.standard_normal(n)) + 1e-6 / np.sqrt(dt) * rng.standard_normal(n)
    assert axis_noise("a", rate, dt).terms["rate_random_walk"].value == pytest.approx(walk, rel=0.1)
    ramp = 1e-6   # a rate growing by R per s: Allan variance R^2 tau^2 / 2
    rate = ramp * np.arange(n) * dt + 1e-5 / np.sqrt(dt) * rng.standard_normal(n)
    fitted = axis_noise("r", rate, dt)
    assert fitted.terms["rate_ramp"].value == pytest.approx(ramp, rel=0.1) and fitted.resolved
    q = 5e-4   # white angle noise of 1 sigma Q: Allan variance 3 Q^2 / tau^2
    rate = np.diff(q * rng.standard_normal(n + 1)) / dt
    assert axis_noise("b", rate, dt).terms["quantization"].value == pytest.approx(q, rel=0.1)


def test_the_noise_of_the_gnss_ins_sim_log_is_the_one_it_was_made_with():
    from odfdist.imu.log import read_log

    log = read_log(Path(__file__).resolve().parents[1] / "data" / "gnss-ins-sim-static-48N")
    noise = measure_noise(*log.rates(), log.dt_s)
    # the simulator's figures (tests/data/.../README.md): ARW 0.002 deg/rt-h, VRW 10 ug/rt-Hz
    assert noise.resolved("gyro") and noise.resolved("accel")
    for axis in noise.gyro:
        assert axis.white / (DEG / 60) == pytest.approx(0.002, rel=0.1)
    for axis in noise.accel:
        assert axis.white / 9.80665e-6 == pytest.approx(10.0, rel=0.1)


def test_a_swaying_base_is_motion_not_noise_and_the_filter_keeps_the_grade():
    quiet = simulate_stationary(PLACE, NAV, 600, 100, 1)
    swaying = simulate_stationary(PLACE, NAV, 600, 100, 1, disturbance=SWAY)
    assert measure_noise(quiet.gyro, quiet.accel, 0.01).resolved("gyro")
    noise = measure_noise(swaying.gyro, swaying.accel, 0.01)
    assert not noise.resolved("gyro") and not noise.resolved("accel")
    inspection = inspect_log(as_log(swaying), options())
    assert inspection.grade.gyro_arw_deg_rt_h == NAV.gyro_arw_deg_rt_h
    assert "masks its noise" in inspection.figures["gyro_arw_deg_rt_h"]["source"]


def test_the_log_noise_replaces_the_grade_and_a_noisier_log_is_warned():
    noisy = Grade("noisy", 0.0035, 0.02, 25.0, 50.0)      # ten times the navigation preset's white noise
    sim = simulate_stationary(PLACE, noisy, 600, 100, 2)
    inspection = inspect_log(as_log(sim), options())
    assert inspection.grade.gyro_arw_deg_rt_h == pytest.approx(0.02, rel=0.1)
    assert inspection.grade.accel_vrw_ug_rt_hz == pytest.approx(50.0, rel=0.1)
    assert inspection.grade.gyro_bias_deg_h == NAV.gyro_bias_deg_h
    texts = [w.message for w in inspection.warnings if w.quantity == "noise"]
    assert any(t.startswith("the log's angle random walk is 0.0") and "x the grade navigation's 0.002 deg/rt-h" in t
               for t in texts)
    kept = inspect_log(as_log(sim), options(noise="grade"))
    assert kept.grade.gyro_arw_deg_rt_h == NAV.gyro_arw_deg_rt_h


# ---------------------------------------------------------------- the simulator against its own analytic truth
def test_perfect_sensors_on_a_swaying_base_mechanize_to_the_analytic_truth():
    sway = Disturbance((0.2, 0.3, 0.05), (3, 4, 6), (0.5, 0.3, -1.0))
    sim = simulate_stationary(PLACE, PERFECT, 120, 100, 1, disturbance=sway)
    C, _, _, v = disturbed_readings(PLACE, sway, sim.time_s, np.random.default_rng([1, 1]))   # the same draw
    theta, dv, _ = sample_increments(as_log(sim))
    phi, dv_b0 = combine(theta, dv, 10)
    mech = mechanize(C[0], phi, dv_b0, 0.1, PLACE.place)
    assert np.degrees(np.abs(attitude_error(mech.attitude[-1], C[-1]))).max() < 1e-4
    # the mechanization starts at rest: it is off by the lever arm's velocity at t = 0, and by nothing else
    horizontal = mech.velocity[:, :2] - (v[::10][: len(mech.velocity), :2] - v[0, :2])
    assert np.abs(horizontal).max() < 2e-4
    assert np.abs(v).max() > 0.01


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_the_inertial_coarse_alignment_follows_sway_where_the_mean_rate_cannot(seed):
    sim = simulate_stationary(PLACE, PERFECT, 61, 100, seed, disturbance=SWAY)
    C = disturbed_readings(PLACE, SWAY, sim.time_s, np.random.default_rng([seed, 1]))[0]
    log = as_log(sim)
    theta, dv, dt = sample_increments(log)
    n = 6000
    phi, dv_b0 = combine(theta[:n], dv[:n], 10)
    wander = find_motion(log.time_s, *log.rates()).rms_velocity_m_s
    inertial = inertial_coarse_align(phi, dv_b0, 0.1, PLACE.place, 0.0, 0.0, wander)
    error = attitude_error(inertial.attitude, C[n])
    assert np.all(np.abs(error) <= 3 * np.sqrt(np.diag(inertial.noise_cov)))   # its expected accuracy holds
    assert np.degrees(np.abs(error[2])) < 0.3
    analytic = coarse_align(dv[:n].sum(0) / dt[:n].sum(), theta[:n].sum(0) / dt[:n].sum(), 60.0, n,
                            PLACE.place).attitude
    assert np.degrees(np.abs(attitude_error(analytic, C[n]))).max() > 1.0


# ---------------------------------------------------------------- disturbed logs, honest and as good as quiet ones
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_disturbed_log_is_aligned_within_3_sigma_and_as_well_as_a_quiet_one(seed):
    results = {}
    for name, disturbance in (("quiet", None), ("disturbed", SWAY)):
        sim = simulate_stationary(PLACE, NAV, 600, 100, seed, disturbance=disturbance)
        prep = prepare_alignment(as_log(sim), options())
        run = run_filter(prep, "odf", "time-varying")
        r = summarize(prep, run, 10**9)
        results[name] = (angle_error_deg(r.attitude.euler_deg, sim.truth_euler_deg), r.attitude.sigma_deg,
                         run.nis.mean() / 2, prep)
    err, sigma, nis, prep = results["disturbed"]
    assert np.all(np.abs(err) <= 3 * sigma)
    assert np.all(sigma <= 2 * results["quiet"][1])
    assert 0.5 < nis < 2.0            # the innovations scatter as the filter expects
    assert prep.coarse.method == "inertial" and results["quiet"][3].coarse.method == "analytic"
    assert prep.zupt_sigma_m_s > 1e-3 > results["quiet"][3].zupt_sigma_m_s


# ---------------------------------------------------------------- MEMS: levelled, no heading made up
def test_a_mems_sensor_is_levelled_its_gyro_bias_measured_and_no_heading_given():
    sim = simulate_stationary(StationaryTrajectory(45.0, 10.0, 100.0, 0.3, 0.0, 135.0), MEMS, 300, 100, 2)
    log = as_log(sim)
    inspection = inspect_log(log, options(MEMS))
    assert inspection.level_only
    level = level_alignment(log, options(MEMS), inspection)
    assert not inspection.gyro.can_gyrocompass(45.0)
    assert level.heading_source is None and "cannot find north" in level.heading_reason
    err = angle_error_deg(level.euler_deg[:2], sim.truth_euler_deg[:2])
    assert np.all(np.abs(err) <= 3 * level.sigma_deg[:2])
    given = level_alignment(log, options(MEMS, heading_deg=135.0, heading_sigma_deg=2.0), inspection)
    assert given.euler_deg[2] == 135.0 and given.sigma_deg[2] == 2.0
    bias_deg_h = sim.gyro_bias_rad_s / (DEG / 3600)
    for result in (level, given):   # the body gyro bias within 3 sigma of the one drawn
        assert np.all(np.abs(result.gyro_bias_body_deg_h - bias_deg_h) <= 3 * result.gyro_bias_sigma_deg_h)
    with pytest.raises(InputError, match="its gyros cannot find north"):
        prepare_alignment(log, options(MEMS), inspection)


def test_a_mems_log_under_a_navigation_grade_is_refused_naming_the_grade():
    sim = simulate_stationary(PLACE, MEMS, 120, 100, 2)
    with pytest.raises(InputError) as info:
        inspect_log(as_log(sim), options())
    text = str(info.value)
    assert text.startswith("`grade` navigation: the gyros read") and "give `grade` mems" in text


# ---------------------------------------------------------------- the checks, with their exact words
def test_the_gyro_magnitude_check_names_a_unit_mistake():
    w = np.array([EARTH_RATE_RAD_S / DEG, 0.0, 0.0])    # deg/s read as rad/s: 57.3x the Earth rate
    with pytest.raises(InputError, match=r"^gyro magnitude: the gyros read 57.3x the Earth rate at rest: deg/s under a "
                                         r"rad/s header\? write gyro_x \(deg/s\)$"):
        check_gyro_magnitude(w, NAV, 1e-9, [])
    with pytest.raises(InputError, match="rad/s under a deg/s header"):
        check_gyro_magnitude(np.array([EARTH_RATE_RAD_S * DEG, 0, 0]), NAV, 1e-9, [])
    warnings: list[LogWarning] = []
    reading = check_gyro_magnitude(np.array([1e-3, 0, 0]), MEMS, 1e-9, warnings)   # a MEMS may read that
    assert not reading.can_gyrocompass(45.0) and not warnings
    reading = check_gyro_magnitude(np.array([1e-3, 0, 0]), NAV, 1e-9, warnings)    # a navigation INS may not
    assert not reading.can_gyrocompass(45.0)
    assert warnings[0].message == ("the gyros read 13.71x the Earth rate at rest (0.0573 deg/s): a bias of at least "
                                   "191.2 deg/h, beyond the grade navigation's 0.0035 deg/h (a MEMS sensor? `grade` mems "
                                   "or a TOML with its figures)")


def test_the_latitude_check_says_where_the_gyros_put_you():
    with pytest.raises(InputError) as info:
        check_latitude_given(-45.0, (45.0, 0.1), "--lat-deg", [])
    assert str(info.value) == ("--lat-deg: -45: the gyros put you at 45.00 +- 0.1 deg N, not 45.00 deg S; give the "
                               "latitude of the place, or --lat-deg auto")
    warnings: list[LogWarning] = []
    check_latitude_given(44.5, (45.0, 0.1), "--lat-deg", warnings)
    assert warnings[0].message == "--lat-deg 44.5: the gyros put you at 45.00 +- 0.1 deg N, not 44.50 deg N"
    sim = simulate_stationary(PLACE, NAV, 600, 100, 3)
    auto = inspect_log(as_log(sim), AlignmentOptions(None, PLACE.lon_deg, PLACE.height_m, NAV))
    assert auto.lat_source == "from the gyros" and abs(auto.lat_deg - 45.0) <= 3 * auto.lat_sigma_deg


def test_gravity_and_roll_checks_warn_in_plain_numbers():
    warnings: list[LogWarning] = []
    f = np.array([0.0, 0.0, -9.80589])
    check_gravity(f, Place(45.0, 0.0, 5000.0), NAV, 5e-5, 600.0, warnings)
    assert warnings[0].quantity == "gravity"
    expected = normal_gravity(45.0, 5000.0)
    assert warnings[0].message == (f"the accelerometers read 9.80589 m/s^2 at rest; normal gravity at 45.00 deg N, 5000 m "
                                   f"is {expected:.5f} m/s^2 ({(9.80589 - expected) / 9.80665e-6:.0f} ug apart): check "
                                   "`lat_deg`, `height_m` and the accelerometers' scale")
    assert "np." not in warnings[0].message
    check_roll(-179.2, warnings)
    assert warnings[1].message == ("roll -179.2 deg: upside down, or the log's axes are not FRD as read? declare them: "
                                   "`axes` flu or `axes` rfu")
    check_roll(179.0, warnings, "flu")   # the hint names the axes not given, never the ones that were
    assert warnings[2].message.endswith("not FLU as read? declare them: `axes` frd or `axes` rfu")


def test_axes_conversions_are_rotations_and_their_own_inverse():
    v = np.random.default_rng(0).standard_normal((5, 3))
    for axes in ("frd", "flu", "rfu"):
        np.testing.assert_array_equal(to_frd(from_frd(v, axes), axes), v)
    np.testing.assert_array_equal(to_frd(np.array([[1.0, 2.0, 3.0]]), "flu"), [[1.0, -2.0, -3.0]])
    np.testing.assert_array_equal(to_frd(np.array([[1.0, 2.0, 3.0]]), "rfu"), [[2.0, 1.0, -3.0]])


# ---------------------------------------------------------------- hostile logs through the command line
@pytest.fixture(scope="module")
def quiet_csv(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hostile")
    sim = simulate_stationary(PLACE, NAV, 300, 100, 1)
    return write_log(sim, "csv", folder / "quiet.csv", NAV, 1), sim


def variant(path: Path, name: str, rows=None, header=None, text=None) -> str:
    out = path.parent / name
    if text is not None:
        out.write_bytes(text)
        return str(out)
    head = header if header is not None else path.read_text().splitlines()[0]
    np.savetxt(out, rows, delimiter=",", header=head, comments="", fmt="%.17g")
    return str(out)


PLACE_ARGS = ["--lat-deg", "45", "--lon-deg", "10", "--height-m", "100"]


def hostile_cases(path: Path):
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    turn, roll, deg, ms = data.copy(), data.copy(), data.copy(), data.copy()
    turn[15000:16000, 3] += np.radians(9.0)                      # 90 deg about z in 10 s
    roll[15000:15100, 4] += 1.0                                   # 1 m forward and stop
    roll[15100:15200, 4] -= 1.0
    deg[:, 1:4] = np.degrees(deg[:, 1:4])
    ms[:, 0] *= 1000
    head = path.read_text().splitlines()[0]
    lines = path.read_text().splitlines()
    return [
        # a cut (--start-s, --end-s) is the user's: motion inside it is refused with its times
        ("turn in place", variant(path, "turn.csv", turn), ["--start-s", "0"], "the vehicle turned (90 deg) between"),
        ("roll forward", variant(path, "roll.csv", roll), ["--start-s", "0"], "the vehicle moved (a velocity change of"),
        ("wrong hemisphere", str(path), ["--lat-deg", "-45"], "the gyros put you at 45.0"),
        ("deg/s as rad/s", variant(path, "deg.csv", deg), [], "deg/s under a rad/s header?"),
        ("time in ms", variant(path, "ms.csv", ms, head.replace("time (s)", "time")), [], "is time in ms?"),
        ("header only", variant(path, "header.csv", text=(head + "\n").encode()), [], "no data rows"),
        ("cut last row", variant(path, "cut.csv", text=("\n".join(lines[:-1] + [lines[-1][:25]]) + "\n").encode()), [],
         "values, the header has 7"),
        ("random bytes", variant(path, "random.bin", text=np.random.default_rng(1).bytes(4000)), [], "not a text file"),
        ("repeated block", variant(path, "repeat.csv", np.vstack([data[:9000], data[6000:9000], data[9000:]])), [],
         "time does not increase at sample 9000"),
        ("5 s gap", variant(path, "gap.csv", np.vstack([data[:9000], data[9500:]])), [], "a gap at sample 9000"),
    ]


def test_hostile_logs_are_refused_in_one_line_a_user_can_act_on(quiet_csv, capsys):
    path, _ = quiet_csv
    for name, log_path, extra, needle in hostile_cases(path):
        args = ["align", log_path, *PLACE_ARGS, *extra]
        code = main(args)
        err = capsys.readouterr().err
        assert code == 2, name
        assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (name, err)
        assert "np.float64" not in err, name


def test_motion_in_an_uncut_log_is_aligned_over_a_still_span_and_said(quiet_csv, capsys):
    """The same turn and push without a cut: aligned over the longest still span (this navigation log
    gyrocompasses), the warning naming the span and the motion, the report's spans around it."""
    path, _ = quiet_csv
    cases = hostile_cases(path)
    for name, log_path, _, _ in cases[:2]:
        assert main(["align", log_path, *PLACE_ARGS, "--json"]) == 0, name
        out = capsys.readouterr()
        payload = json.loads(out.out)
        still = payload["still"]
        assert len(still["spans_s"]) == 2 and still["used_s"] == max(still["spans_s"], key=lambda s: s[1] - s[0])
        assert still["spans_s"][0][1] <= 150.0 <= still["spans_s"][1][0]          # the motion at 150 s is in neither
        assert "aligned over the still span" in out.err and "the longest, for gyrocompassing" in out.err


def test_time_in_ms_declared_in_the_header_is_read_as_such(quiet_csv, tmp_path):
    from odfdist.imu.log import read_log

    path, _ = quiet_csv
    data = np.loadtxt(path, delimiter=",", skiprows=1)[:3000]
    data[:, 0] *= 1000
    head = path.read_text().splitlines()[0].replace("time (s)", "time (ms)")
    log = read_log(variant(tmp_path / "x.csv", "ms-declared.csv", data, head))
    assert log.dt_s == pytest.approx(0.01) and log.duration_s == pytest.approx(29.99)


def test_forward_left_up_read_as_frd_is_answered_with_the_hint_and_declared_is_right(quiet_csv, capsys, tmp_path):
    _, sim = quiet_csv
    flu = write_log(sim, "csv", tmp_path / "flu.csv", NAV, 1, axes="flu")
    assert main(["align", str(flu), *PLACE_ARGS, "--json"]) == 0
    out = capsys.readouterr()
    payload = json.loads(out.out)
    assert abs(payload["roll_deg"]) > 170
    assert ("warning: roll: roll -179.0 deg: upside down, or the log's axes are not FRD as read? declare them: --axes flu "
            "or --axes rfu") in out.err
    assert [w["quantity"] for w in payload["warnings"]] == ["roll"]
    assert main(["align", str(flu), *PLACE_ARGS, "--axes", "flu", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert abs(payload["truth_error_deg"]["roll"]) <= 3 * payload["sigma_deg"]["roll"] and not payload["warnings"]


# ---------------------------------------------------------------- closed loop and the commands
def test_closed_loop_matches_feed_forward_where_both_hold():
    sim = simulate_stationary(PLACE, NAV, 300, 20, 4)
    out = {}
    for loop in ("feed-forward", "closed"):
        prep = prepare_alignment(as_log(sim), options(loop=loop))
        out[loop] = summarize(prep, run_filter(prep, "odf", "time-varying"), 10**9).attitude
    diff = angle_error_deg(out["closed"].euler_deg, out["feed-forward"].euler_deg)
    assert np.all(np.abs(diff) < 0.2 * out["closed"].sigma_deg)
    # the same estimation error, so the same actual covariance (the angles' Jacobian is taken at each one's attitude)
    np.testing.assert_allclose(out["closed"].sigma_deg, out["feed-forward"].sigma_deg, rtol=1e-6)


def test_align_closed_loop_answers_as_feed_forward_does(quiet_csv, capsys):
    path, sim = quiet_csv
    answers = {}
    for loop in ("feed-forward", "closed"):
        assert main(["align", str(path), *PLACE_ARGS, "--loop", loop, "--json"]) == 0
        answers[loop] = json.loads(capsys.readouterr().out)
    assert answers["closed"]["alignment"] == "closed"
    for angle in ("roll", "pitch", "heading"):
        closed, ff = answers["closed"], answers["feed-forward"]
        assert abs(closed["truth_error_deg"][angle]) <= 3 * closed["sigma_deg"][angle]
        assert abs(closed[f"{angle}_deg"] - ff[f"{angle}_deg"]) < 0.2 * ff["sigma_deg"][angle]


def test_the_noise_command_writes_a_grade_that_align_reads(tmp_path, capsys):
    noisy = Grade("noisy", 0.0035, 0.02, 25.0, 50.0)
    sim = simulate_stationary(PLACE, noisy, 300, 100, 6)
    path = write_log(sim, "csv", tmp_path / "n.csv", noisy, 6)
    assert main(["noise", str(path), "--out", str(tmp_path / "out"), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["gyro_arw_deg_rt_h"] == pytest.approx(0.02, rel=0.1) and payload["resolved"]["gyro"]
    assert set(payload["axes"]["gyro_x"]) == {"quantization", "white", "bias_instability", "rate_random_walk",
                                              "rate_ramp"}
    assert (tmp_path / "out" / "allan.png").stat().st_size > 10_000
    grade = load_grade(str(tmp_path / "out" / "grade.toml"))
    assert grade.accel_vrw_ug_rt_hz == pytest.approx(50.0, rel=0.1) and grade.gyro_bias_deg_h == NAV.gyro_bias_deg_h


def test_align_out_writes_innovations_and_allan_and_reports_where_the_figures_came_from(tmp_path, capsys):
    sim = simulate_stationary(PLACE, NAV, 300, 100, 7, disturbance=SWAY)
    path = write_log(sim, "csv", tmp_path / "d.csv", NAV, 7)
    assert main(["align", str(path), *PLACE_ARGS, "--out", str(tmp_path / "o"), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["alignment_mode"] == "gyrocompass"
    names = {Path(p).name for p in payload["files"]}
    assert {"innovations.png", "allan.png", "innovations-odf.csv", "attitude.png"} <= names
    assert payload["coarse_method"] == "inertial"
    assert payload["figures"]["accel_bias_ug"]["source"] == "grade navigation"
    assert payload["zupt_sigma_m_s"]["source"] == "log (mechanized velocity)"
    assert 0.3 < payload["innovations"]["mean_over_expected"] < 3
    nis = np.loadtxt(tmp_path / "o" / "innovations-odf.csv", delimiter=",", skiprows=1)
    assert nis.shape[1] == 2 and np.all(nis[:, 1] >= 0)
