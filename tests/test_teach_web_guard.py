"""The teaching web app answers only its own page: other `Host`s (DNS rebinding) and other sites'
POSTs are refused, and served beyond loopback it needs the token it prints. Real server, real HTTP on
loopback; the page with its token in the real headless Chromium."""

from __future__ import annotations

import http.client
import json
import os

import pytest

if not os.environ.get("P3_REQUIRE_BROWSER"):
    pytest.importorskip("fastapi")
import p3  # noqa: E402
from p3.teach.web import BrowserOperator  # noqa: E402


def request(port: int, path: str, host: str, method: str = "GET", body: dict | None = None, headers: dict | None = None) -> tuple[int, dict, str]:
    """One request to 127.0.0.1:port with the given Host header: (status, response headers, body)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.putrequest(method, path, skip_host=True)
        conn.putheader("Host", host)
        data = json.dumps(body).encode() if body is not None else b""
        for k, v in {**(headers or {}), **({"Content-Type": "application/json", "Content-Length": str(len(data))} if body is not None else {})}.items():
            conn.putheader(k, v)
        conn.endheaders(data or None)
        r = conn.getresponse()
        return r.status, dict(r.getheaders()), r.read().decode()
    finally:
        conn.close()


@pytest.fixture()
def loopback():
    with BrowserOperator(p3.Workspace(), port=0) as op:
        yield op


def test_loopback_app_answers_its_own_names_and_refuses_others(loopback):
    port = loopback.port
    assert loopback.token is None and "token" not in loopback.url
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}"):
        status, _, body = request(port, "/api/state", host)
        assert status == 200, (host, body)
    for host in ("evil.example", f"evil.example:{port}", "127.0.0.1:1", f"10.0.0.1:{port}", ""):
        status, _, body = request(port, "/api/state", host)
        assert status == 421 and "does not serve the host" in body, (host, status, body)
    status, _, _ = request(port, "/", "evil.example")
    assert status == 421  # the page itself too


def test_posts_from_another_site_are_refused_before_they_reach_the_loop(loopback):
    port = loopback.port
    correction = {"request": 1, "x": 0.5, "y": 0.0, "theta": 0.0}
    status, _, body = request(port, "/api/correction", f"127.0.0.1:{port}", "POST", correction, {"Origin": "http://evil.example"})
    assert status == 403 and "refused" in body
    # The page's own origin gets through to the API (no proposal is waiting: 409, not a refusal).
    status, _, body = request(port, "/api/correction", f"127.0.0.1:{port}", "POST", correction, {"Origin": f"http://127.0.0.1:{port}"})
    assert status == 409, body


def test_served_on_every_interface_it_needs_its_token(capfd):
    with BrowserOperator(p3.Workspace(), host="0.0.0.0", port=0) as op:
        port, token = op.port, op.token
        assert token and op.url.endswith(f"?token={token}")
        assert "warning" in capfd.readouterr().err and token
        host = f"127.0.0.1:{port}"
        status, _, body = request(port, "/api/state", host)
        assert status == 401 and "token" in body
        assert request(port, "/api/state", host, headers={"X-P3-Token": "wrong"})[0] == 401
        assert request(port, "/api/state", host, headers={"X-P3-Token": token})[0] == 200
        # The printed URL sets the token as a cookie for the page's own requests.
        status, headers, _ = request(port, f"/?token={token}", host)
        assert status == 200 and f"p3_teach_token_{port}={token}" in headers.get("set-cookie", "")
        assert request(port, "/api/state", host, headers={"Cookie": f"p3_teach_token_{port}={token}"})[0] == 200
        assert request(port, "/api/state", host, headers={"Cookie": f"p3_teach_token_1={token}"})[0] == 401  # another port's cookie
        assert request(port, "/api/state", host, headers={"X-P3-Token": "jeton-é"})[0] == 401  # any text is compared, not a 500


def test_the_page_works_with_its_token_in_chromium(browser):
    with BrowserOperator(p3.Workspace(), host="0.0.0.0", port=0) as op:
        browser.get(f"http://127.0.0.1:{op.port}/?token={op.token}")
        state = browser.execute_async_script(
            "const done = arguments[0]; fetch('/api/state').then(r => r.json().then(j => done([r.status, j.workspace.shape])))"
        )
        assert state == [200, [320, 160]]
        assert "token" not in browser.current_url  # dropped from the address bar once in the cookie
        browser.get(f"http://127.0.0.1:{op.port}/api/state")  # the cookie the page got
        assert '"workspace"' in browser.page_source
        browser.delete_all_cookies()
        browser.get(f"http://127.0.0.1:{op.port}/api/state")
        assert "needs its token" in browser.page_source


def test_the_page_fits_a_small_window_and_zooms_on_the_gripper(browser):
    import threading

    import numpy as np
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    from p3.teach import Heightmap, Proposal

    browser.set_window_size(1000, 900)
    rows, cols = p3.Workspace().shape
    observation = Heightmap(np.zeros((rows, cols), np.float32), np.full((rows, cols, 3), 90, np.uint8))
    # A pick near the far edge of the table (the last rows), where a page taller than the window hid it.
    proposal = Proposal("pick", p3.SE2(0.6, 0.47, 0.3), observation, demo=0, step=0)
    with BrowserOperator(p3.Workspace(), port=0) as op:
        answers = []
        waiting = threading.Thread(target=lambda: answers.append(op.correct(proposal)))
        waiting.start()
        browser.get(op.url)

        def zoom_centre(driver):
            return driver.execute_script("return Array.from(document.getElementById('zoom').getContext('2d').getImageData(120, 120, 1, 1).data)")

        WebDriverWait(browser, 30).until(lambda d: zoom_centre(d)[:3] == [0, 229, 255])  # the pick's colour, at the zoom's centre
        geometry = browser.execute_script(
            "const r = document.getElementById('color').getBoundingClientRect();"
            "return [r.bottom, r.top + (0.47 + 0.5) / 0.003125 * (r.height / 320), window.innerHeight, r.height]"
        )
        bottom, pick_v, inner, height = geometry
        assert bottom <= inner and pick_v <= inner, geometry  # the whole table and the pick are on screen
        assert height < 320 * 3  # drawn smaller than the full 3 screen pixels per cell to fit
        browser.find_element(By.ID, "accept").click()
        waiting.join(timeout=10)
        assert answers and answers[0].accepted and answers[0].pose == proposal.pose
