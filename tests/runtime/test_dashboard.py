"""The dashboard in a real headless Chromium: plots fill with arriving data, a stopped subsystem shows as down."""

import os
import shutil
import signal
import time

import pytest

from odfdist.runtime.run.processes import free_port

from .browser import HAVE_BROWSER, chromium, get_json

if not HAVE_BROWSER:
    pytest.skip("chromium and chromedriver are not installed here", allow_module_level=True)

from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402


@pytest.fixture
def browser(tmp_path):
    yield from chromium(tmp_path, 1600)


def test_dashboard_streams_estimates_and_marks_a_stopped_subsystem_down(router, browser, tmp_path):
    endpoint, cluster = router
    port = free_port()
    common = ["--run-id", "dash", "--connect", endpoint]
    cluster.start("coordinator", ["coordinator", *common, "--duration-s", "120", "--dashboard", str(port),
                                  "--dashboard-hold-s", "60", "--step-timeout-s", "60"])
    cluster.start("source", ["source", *common, "--speed", "4"])  # 40 steps/s: a 30 s run
    subs = {i: cluster.start(f"subsystem-{i}", ["subsystem", *common, "--index", str(i)]) for i in (1, 2)}
    url = f"http://127.0.0.1:{port}/"
    deadline = time.monotonic() + 60
    while True:
        try:
            if get_json(url + "state")["count"] > 20:
                break
        except OSError:
            pass
        assert time.monotonic() < deadline, "the run did not start"
        time.sleep(0.2)

    browser.get(url)
    wait = WebDriverWait(browser, 20, poll_frequency=0.2)
    # read the DOM in one script call: the page rebuilds the status rows on every event
    attr = lambda element_id, name: browser.execute_script(
        "const e = document.getElementById(arguments[0]); return e ? e.getAttribute(arguments[1]) : null;",
        element_id, name)
    text = lambda element_id: browser.execute_script(
        "const e = document.getElementById(arguments[0]); return e ? e.textContent : '';", element_id)
    points = lambda: int(attr("state-phiD", "data-points") or 0)
    wait.until(lambda d: points() > 20)
    first = points()
    wait.until(lambda d: points() > first + 20)  # data keeps arriving through the event stream
    for name in ("diff", "innov"):
        assert int(attr(name, "data-points")) > 20
    assert attr("status-subsystem-2", "data-state") == "up"
    # the speedup measured in this run, live: the gain phase is over, the step row waits for the end
    wait.until(lambda d: "gain synthesis (s)" in text("speedup"))
    cells = browser.execute_script(
        "return [...document.querySelectorAll('#speeduptable tbody tr:first-child td')].map(t => t.textContent)")
    assert cells[0] == "gain synthesis (s)" and all(float(c) > 0 for c in cells[1:6])
    assert "timed when the run ends" in text("speedup")

    os.kill(subs[2].popen.pid, signal.SIGKILL)
    wait.until(lambda d: attr("status-subsystem-2", "data-state") == "down")
    assert "down" in text("status-subsystem-2")
    assert attr("status-subsystem-1", "data-state") == "up"
    assert "subsystem-2 is gone" in text("error")
    shot = tmp_path / "dashboard.png"
    browser.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000
    artifacts = os.environ.get("ODFDIST_ARTIFACTS")
    if artifacts:
        shutil.copy(shot, os.path.join(artifacts, "dashboard.png"))


def test_the_state_is_strict_json_where_a_value_is_unknown():
    """A 1 sigma the coordinator no longer holds, or a step not checked, is null: the browser's
    JSON.parse takes no NaN."""
    import json as json_module

    from odfdist.runtime.services.dashboard import DashboardState

    state = DashboardState(run_id="r", mode="fixed", steps=10, rate_hz=10.0, state_names=["a", "b"],
                           measurement_names=["z"], state_units={}, subsystems={}, bench_path=None)
    state.record_step(1, [1.0, 2.0], [float("nan"), 0.5], float("nan"), [0.1])
    text = json_module.dumps(state.snapshot())
    json_module.loads(text, parse_constant=lambda name: (_ for _ in ()).throw(AssertionError(name)))
    series = state.snapshot()["series"]
    assert series["sigma"] == [[None, 0.5]] and series["diff"] == [None]
