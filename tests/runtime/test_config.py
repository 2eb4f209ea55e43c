"""Keys and Zenoh configurations: one helper, explicit endpoints, clear errors."""

import json

import pytest

from odfdist.runtime.transport.keys import Keys, check_run_id
from odfdist.runtime.transport.zconfig import SERVICE_CONFIGS, config_template, session_config


def test_keys_live_under_the_run():
    k = Keys("abc-1")
    assert k.exchange(2, 1) == "odf/abc-1/exchange/2/1"
    assert k.estimate(3) == "odf/abc-1/estimate/3"
    assert k.alive("source") == "odf/abc-1/alive/source"
    for key in (k.config, k.control, k.measurement, k.status("x")):
        assert key.startswith("odf/abc-1/")


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "x" * 65, "sp ace"])
def test_bad_run_ids_are_rejected(bad):
    with pytest.raises(ValueError, match="run id"):
        check_run_id(bad)


@pytest.mark.parametrize("service", SERVICE_CONFIGS)
def test_shipped_configs_have_multicast_scouting_off_and_explicit_tcp(service):
    import zenoh

    conf = zenoh.Config.from_json5(config_template(service))
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    endpoints = json.loads(conf.get_json("listen/endpoints" if service == "router" else "connect/endpoints"))
    assert endpoints and all(e.startswith("tcp/") for e in endpoints)


@pytest.mark.parametrize("service", SERVICE_CONFIGS)
def test_session_config_sets_endpoints_and_mode(service):
    conf = session_config(service, connect=["tcp/127.0.0.1:7000"] if service != "router" else [],
                          listen=["tcp/127.0.0.1:7001"] if service == "router" else None)
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    if service == "router":
        assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7001"]
    else:
        assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7000"]
        client = session_config(service, connect=["tcp/127.0.0.1:7000"], mode="client")
        assert json.loads(client.get_json("mode")) == "client" and json.loads(client.get_json("listen/endpoints")) == []


@pytest.mark.parametrize("kwargs, needle", [
    ({"connect": ["127.0.0.1:7447"]}, "--connect"),
    ({"connect": ["tcp/127.0.0.1:99999"]}, "99999"),
    ({"listen": ["udp//x"]}, "--listen"),
    ({"mode": "mesh"}, "--zenoh-mode"),
    ({"path": "/nonexistent.json5"}, "--zenoh-config"),
])
def test_bad_configuration_arguments_name_the_value(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        session_config("subsystem", **kwargs)


def test_an_imu_spec_travels_as_json_and_comes_back_the_same(tmp_path):
    """launch writes the run's specification, the coordinator and the source read it: the IMU part's
    log source and alignment options (the grade's figures included) survive the trip unchanged, and a
    table that is not theirs is refused naming it."""
    import json

    from odfdist.errors import InputError
    from odfdist.imu.align import AlignmentOptions
    from odfdist.imu.grade import PRESETS
    from odfdist.imu.log import LogSource
    from odfdist.runtime.run.spec import ImuSpec

    spec = ImuSpec(LogSource(str(tmp_path / "imu.csv"), "csv", axes="flu", start_s=2.0),
                   AlignmentOptions(None, 10.0, 100.0, PRESETS["tactical"], rate_hz=5.0, coarse_s=30.0, noise="grade"))
    back = ImuSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert back == spec and back.options.grade == PRESETS["tactical"]
    bad = spec.to_dict()
    bad["options"]["grade"]["gyro_bias_deg_h"] = -1.0
    with pytest.raises(InputError, match=r"^imu: options: grade: gyro_bias_deg_h: -1"):
        ImuSpec.from_dict(bad)
    with pytest.raises(InputError, match=r"^imu: \{'path': 'x'\} is not an IMU specification"):
        ImuSpec.from_dict({"path": "x"})
