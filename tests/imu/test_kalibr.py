"""Kalibr's imu.yaml in and out (imu.kalibr): `noise --kalibr` writes it, `--grade` reads it.

References: PyYAML (an independent YAML reader) for what odfdist writes, the simulator's own noise
figures for what the Allan fit measures, Kalibr's unit conversions in closed form, and a file in
the layout allan_variance_ros writes (its README's example, values from Kalibr's ADIS16448 file)."""

import json
import math

import pytest
import yaml

from odfdist.cli import main
from odfdist.errors import InputError
from odfdist.imu.grade import PRESETS
from odfdist.imu.gradesource import load_grade
from odfdist.imu.kalibr import read_kalibr
from odfdist.imu.simulate import StationaryTrajectory, simulate_stationary, write_log

PLACE = StationaryTrajectory(45.0, 10.0, 100.0, 1.0, -2.0, 30.0)
WHERE = ["--lat-deg", "45", "--lon-deg", "10", "--height-m", "100"]
ALLAN_VARIANCE_ROS = """#Accelerometer
accelerometer_noise_density: 0.006 
accelerometer_random_walk: 0.0002 

#Gyroscope
gyroscope_noise_density: 0.0004 
gyroscope_random_walk: 4.0e-06 

rostopic: '/sensors/imu' #Make sure this is correct
update_rate: 200.0 #Make sure this is correct

"""


def test_noise_to_kalibr_to_align_round_trip(tmp_path, capsys):
    """A MEMS log's measured noise written as imu.yaml: PyYAML reads Kalibr's keys in Kalibr's units
    (the simulator's ARW and VRW as rad/s/rt-Hz and m/s^2/rt-Hz within 10 %, the log's rate), and
    `align --grade imu.yaml` runs on those figures with --grade's turn-on biases."""
    grade = PRESETS["mems"]
    sim = simulate_stationary(PLACE, grade, 600.0, 100.0, 5)
    log = write_log(sim, "csv", tmp_path / "mems.csv", grade, 5)
    out = tmp_path / "imu.yaml"
    assert main(["noise", str(log), "--grade", "mems", "--kalibr", str(out)]) == 0
    capsys.readouterr()
    data = yaml.safe_load(out.read_text())
    assert data["gyroscope_noise_density"] == pytest.approx(grade.arw_rad_rt_s, rel=0.1)
    assert data["accelerometer_noise_density"] == pytest.approx(grade.vrw_m_s_rt_s, rel=0.1)
    assert data["update_rate"] == 100 and data["rostopic"] == "/imu0"
    assert data["gyroscope_random_walk"] > 0 and data["accelerometer_random_walk"] > 0
    read = load_grade(str(out))
    assert read.gyro_arw_deg_rt_h == pytest.approx(data["gyroscope_noise_density"] * 180 / math.pi * 60, rel=1e-5)
    assert read.accel_vrw_ug_rt_hz == pytest.approx(data["accelerometer_noise_density"] / 9.80665e-6, rel=1e-5)
    assert (read.gyro_bias_deg_h, read.accel_bias_ug) == (grade.gyro_bias_deg_h, grade.accel_bias_ug)
    assert main(["align", str(log), *WHERE, "--grade", str(out), "--noise", "grade", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["figures"]["gyro_arw_deg_rt_h"]["value"] == pytest.approx(read.gyro_arw_deg_rt_h, rel=1e-9)


def test_an_allan_variance_ros_file_is_read_in_kalibr_units(tmp_path):
    """The layout allan_variance_ros writes (quoted topic, trailing comments): Kalibr's densities in
    odfdist's units by the closed forms (rad/s/rt-Hz * 180/pi * 60 = deg/rt-h; m/s^2/rt-Hz / g0e-6 =
    ug/rt-Hz), the topic unquoted; without odfdist's bias keys the nearest preset's (named)."""
    path = tmp_path / "imu.yaml"
    path.write_text(ALLAN_VARIANCE_ROS)
    kalibr = read_kalibr(path)
    assert kalibr.rostopic == "/sensors/imu" and kalibr.update_rate == 200.0
    grade = load_grade(str(path))
    assert grade.gyro_arw_deg_rt_h == pytest.approx(0.0004 * 180 / math.pi * 60)   # 1.375 deg/rt-h
    assert grade.accel_vrw_ug_rt_hz == pytest.approx(0.006 / 9.80665e-6)            # 611.8 ug/rt-Hz
    assert "turn-on biases of the consumer grade" in grade.name
    assert grade.gyro_bias_deg_h == PRESETS["consumer"].gyro_bias_deg_h
    path.write_text(ALLAN_VARIANCE_ROS + "gyro_bias_deg_h: 50\naccel_bias_ug: 2000\n")
    grade = load_grade(str(path))
    assert (grade.gyro_bias_deg_h, grade.accel_bias_ug) == (50.0, 2000.0) and "Kalibr" not in grade.name


@pytest.mark.parametrize("text, needle", [
    ("imu0:\n  gyroscope_noise_density: 1e-4\n", "line 2: 'gyroscope_noise_density: 1e-4' is not a 'key: value' line"),
    (ALLAN_VARIANCE_ROS.replace("update_rate: 200.0", ""), "missing ['update_rate']"),
    (ALLAN_VARIANCE_ROS.replace("0.0004", "fast"), "gyroscope_noise_density: 'fast' is not a number"),
    (ALLAN_VARIANCE_ROS.replace("0.0004", "-0.0004"), "gyroscope_noise_density"),
    (ALLAN_VARIANCE_ROS + "gyroscope_bias: 3\n", "unknown key(s) ['gyroscope_bias']"),
])
def test_a_bad_imu_yaml_gets_one_line_naming_it(tmp_path, text, needle):
    path = tmp_path / "imu.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as caught:
        load_grade(str(path))
    assert needle in str(caught.value) and str(path) in str(caught.value)
