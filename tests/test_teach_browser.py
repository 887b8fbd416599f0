"""The browser operator end to end in a real headless Chromium (Debian's chromium and chromedriver,
driven by selenium): the page loads and shows the loop's proposal (the pose the teaching loop handed
the operator, and the gripper drawn there on the observation, read back from the canvas), a drag and a
rotation correct it (the drawing follows), accept, and the stored sample holds the pose the page
showed. `.ci/run` installs Chromium and sets P3_REQUIRE_BROWSER=1, so that there a missing browser
fails instead of skipping."""

from __future__ import annotations

import math
import os
import threading

import numpy as np
import pytest

if not os.environ.get("P3_REQUIRE_BROWSER"):
    pytest.importorskip("fastapi")
    pytest.importorskip("selenium")
from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from selenium.webdriver.common.actions.wheel_input import ScrollOrigin  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

from p3.config import InferenceConfig, ModelConfig, TrainConfig  # noqa: E402
from p3.data import Demonstrations  # noqa: E402
from p3.teach import SimRobot, TeachConfig, read_log, teach, training_status  # noqa: E402
from p3.teach.web import BrowserOperator  # noqa: E402

SCALE = 3  # screen pixels per observation pixel, as the page draws them where the window holds it (1100 x 1400)


def shown_pose(driver) -> tuple[str, dict]:
    el = driver.find_element(By.ID, "pose")
    return el.get_attribute("data-kind"), {k: float(el.get_attribute(f"data-{k}")) for k in ("x", "y", "theta")}


class RecordingOperator(BrowserOperator):
    """The browser operator, keeping every proposal the teaching loop hands it."""

    def __init__(self, *args, **kwargs) -> None:
        self.proposals = []
        super().__init__(*args, **kwargs)

    def correct(self, proposal):
        self.proposals.append(proposal)
        return super().correct(proposal)


# The page's drawing colours (teach.html): the proposal's gripper, pick and place.
GRIPPER_RGB = {"pick": (0x00, 0xE5, 0xFF), "place": (0xFF, 0xD4, 0x00)}


def canvas_rgba(driver, canvas: str, u: float, v: float) -> tuple[int, ...]:
    """The colour of the canvas pixel at canvas coordinates (u, v)."""
    return tuple(driver.execute_script(f"return Array.from(document.getElementById('{canvas}').getContext('2d').getImageData({int(u)}, {int(v)}, 1, 1).data);"))


def drawn_at(workspace, pose: dict) -> tuple[float, float]:
    """Where the page draws the gripper's centre for a pose: columns follow x, rows y, SCALE per pixel."""
    (x0, _), (y0, _), _ = workspace.bounds
    return (pose["x"] - x0) / workspace.pixel_size * SCALE, (pose["y"] - y0) / workspace.pixel_size * SCALE


def check_the_canvas_draws(driver, canvas: str, workspace, kind: str, pose: dict, observation: np.ndarray | None) -> None:
    """The gripper's centre dot in the proposal's colour where the pose is, and (for the colour view)
    the observation itself away from the gripper: the corner pixel of the image, three screen pixels per
    observation pixel. Waits for the image to load."""
    u, v = drawn_at(workspace, pose)
    WebDriverWait(driver, 30, poll_frequency=0.1).until(lambda d: canvas_rgba(d, canvas, 1, 1)[3] == 255, f"the {canvas} canvas stays blank: no image drawn")
    assert canvas_rgba(driver, canvas, u, v) == (*GRIPPER_RGB[kind], 255), (canvas, u, v)
    if observation is not None:
        np.testing.assert_allclose(canvas_rgba(driver, canvas, 1, 1)[:3], observation[0, 0], atol=2)
        rows, cols = observation.shape[:2]
        np.testing.assert_allclose(canvas_rgba(driver, canvas, SCALE * cols - 2, SCALE * rows - 2)[:3], observation[-1, -1], atol=2)


def wait_for(driver, kind: str, after: str = "") -> str:
    """Waits until the page shows a proposal of `kind` with a request id other than `after`."""

    def ready(d):
        el = d.find_element(By.ID, "pose")
        request = el.get_attribute("data-request")
        return request if el.get_attribute("data-kind") == kind and request not in ("", after) else False

    return WebDriverWait(driver, 120, poll_frequency=0.1).until(ready)


def test_a_person_corrects_pick_and_place_in_the_browser_and_the_sample_holds_what_the_page_showed(browser, tmp_path):
    robot = SimRobot("block-insertion-cube", render="ortho")
    operator = RecordingOperator(robot.workspace, port=0, status=lambda: training_status(tmp_path), timeout=300)
    model = ModelConfig.preset("tiny", transport="qr")
    errors = []

    def run():
        try:
            teach("block-insertion-cube", robot, operator, tmp_path, model, TrainConfig(batch_size=1), TeachConfig(demos=1, steps_per_demo=2), InferenceConfig.discrete(4, 8), max_steps=1, progress=False)
        except Exception as e:  # reported by the test below
            errors.append(e)

    loop = threading.Thread(target=run)
    loop.start()
    try:
        browser.get(operator.url)
        assert browser.title == "p3 teach"
        ps = robot.workspace.pixel_size

        # The pick: the page shows the loop's proposal and draws it there; a drag moves it, five presses
        # of E turn it by 5 degrees.
        request = wait_for(browser, "pick")
        _, proposed = shown_pose(browser)
        (proposal,) = operator.proposals
        assert proposal.kind == "pick" and proposed == {"x": proposal.pose.x, "y": proposal.pose.y, "theta": proposal.pose.theta}
        canvas = browser.find_element(By.ID, "color")
        assert canvas.get_property("width") == SCALE * robot.workspace.shape[1]
        check_the_canvas_draws(browser, "color", robot.workspace, "pick", proposed, np.asarray(proposal.observation.color))
        ActionChains(browser).move_to_element(canvas).click_and_hold().move_by_offset(30, 18).release().perform()
        for _ in range(5):
            ActionChains(browser).send_keys("e").perform()
        _, pick = shown_pose(browser)
        check_the_canvas_draws(browser, "color", robot.workspace, "pick", pick, None)
        np.testing.assert_allclose([pick["x"] - proposed["x"], pick["y"] - proposed["y"]], [30 / SCALE * ps, 18 / SCALE * ps], atol=1e-9)
        assert math.isclose(pick["theta"] - proposed["theta"], math.radians(5), abs_tol=1e-9)
        text = browser.find_element(By.ID, "pose").text
        assert text.startswith("pick:") and f"{pick['x'] * 1000:.1f} mm" in text
        browser.find_element(By.ID, "accept").click()

        # The place, proposed for the corrected pick: a drag and one wheel notch (+1 degree), accepted with Enter.
        wait_for(browser, "place", after=request)
        _, proposed = shown_pose(browser)
        assert len(operator.proposals) == 2
        proposal = operator.proposals[1]
        assert proposal.kind == "place" and proposed == {"x": proposal.pose.x, "y": proposal.pose.y, "theta": proposal.pose.theta}
        assert proposal.pick is not None and (proposal.pick.x, proposal.pick.y) == pytest.approx((pick["x"], pick["y"]), abs=1e-12)
        assert abs(math.remainder(proposal.pick.theta - pick["theta"], 2 * math.pi)) < 1e-12  # for the corrected pick
        check_the_canvas_draws(browser, "height", robot.workspace, "place", proposed, None)
        canvas = browser.find_element(By.ID, "height")
        ActionChains(browser).move_to_element(canvas).click_and_hold().move_by_offset(-12, 9).release().perform()
        ActionChains(browser).scroll_from_origin(ScrollOrigin.from_element(canvas), 0, 100).perform()
        _, place = shown_pose(browser)
        np.testing.assert_allclose([place["x"] - proposed["x"], place["y"] - proposed["y"]], [-12 / SCALE * ps, 9 / SCALE * ps], atol=1e-9)
        assert math.isclose(place["theta"] - proposed["theta"], math.radians(1), abs_tol=1e-9)
        ActionChains(browser).send_keys("\n").perform()

        loop.join(timeout=300)
        assert not loop.is_alive() and not errors, errors
    finally:
        operator.close()
        loop.join(timeout=30)

    log = read_log(tmp_path)
    assert len(log) == 1 and log[0]["steps"][0]["pick"]["accepted"] is False
    demos = Demonstrations(tmp_path / "samples")
    (episode,) = list(demos)
    # What the page showed is what is stored (theta wrapped to (-pi, pi]).
    for stored, shown in ((episode.pick[0], pick), (episode.place[0], place)):
        np.testing.assert_allclose(stored[:2], [shown["x"], shown["y"]], atol=1e-12)
        assert abs(math.remainder(stored[2] - shown["theta"], 2 * math.pi)) < 1e-12
