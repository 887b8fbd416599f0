import os
import shutil

import pytest
from hypothesis import settings

# CI runs the property tests derandomized: the same examples every run, so a red CI is reproducible.
settings.register_profile("ci", derandomize=True, deadline=None)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")


@pytest.fixture()
def browser():
    """A real headless Chromium (Debian's chromium and chromedriver, driven by selenium); skipped where
    missing, unless P3_REQUIRE_BROWSER is set (as `.ci/run` does), where it fails."""
    if not (CHROMIUM and CHROMEDRIVER):
        if os.environ.get("P3_REQUIRE_BROWSER"):
            pytest.fail("P3_REQUIRE_BROWSER is set but chromium or chromedriver is missing")
        pytest.skip("needs Debian's chromium and chromium-driver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1100,1400"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    yield driver
    driver.quit()
