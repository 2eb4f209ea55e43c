"""A real headless Chromium for the dashboard tests (Debian's chromium and chromium-driver), and
the dashboard's JSON read as a client reads it."""

import json
import os
import shutil
import urllib.request

import pytest

CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")
if not (CHROMIUM and CHROMEDRIVER) and os.environ.get("CI"):
    raise RuntimeError("CI must install Debian's chromium and chromium-driver (.ci/run does)")
HAVE_BROWSER = bool(CHROMIUM and CHROMEDRIVER)
needs_browser = pytest.mark.skipif(not HAVE_BROWSER, reason="chromium and chromedriver are not installed here")


def get_json(url):
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


def chromium(tmp_path, height_px: int):
    """A headless Chromium 1300 px wide (a generator: the fixture's body), quit after the test."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service as ChromeService

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tmp_path / 'chrome'}", f"--window-size=1300,{height_px}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=ChromeService(CHROMEDRIVER), options=opts)
    try:
        yield driver
    finally:
        driver.quit()
