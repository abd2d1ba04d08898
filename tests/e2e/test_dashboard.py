"""The dashboard in a real browser: Debian's headless Chromium, driven by Selenium through Debian's chromedriver (the
two come from one source package, so their versions always match; nothing is downloaded), over the whole cluster
with the API key set.

Through the page alone: a task is refused without the key and its error shown; with the key pasted, a block pick
with a gripper slip after the lift is submitted through the form and followed live (the camera image changes, the
running node is highlighted and the tier-2 decision reaches the timeline while it runs), then shown succeeded with
the injection on the timeline and the tier that handled it. The e-stop and cancel buttons act on the cluster. A
screenshot is saved in the test's folder.
"""

from __future__ import annotations

import hashlib
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from selenium import webdriver
from selenium.common.exceptions import TimeoutException
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.remote.webdriver import WebDriver
from selenium.webdriver.support.ui import Select, WebDriverWait

from services.cluster import Cluster

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

KEY = "dashboard-key-0123456789abcdef"
WAIT_S = 60.0  # the longest any page state is waited for
POLL_S = 0.05  # how often the page is looked at while waiting: a block pick lasts a few seconds
INSTRUCTION = "pick up the red block"
BROWSER_ARGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,1250")

# What the page shows now, read in one go (the page redraws parts of itself as events come).
SNAPSHOT = """
const now = document.querySelector('#program .ln.now');
const task = document.getElementById('task');
return {
  status: document.getElementById('task-status').dataset.status || '',
  final: task.dataset.final === 'true',
  frame: document.getElementById('camera-img').getAttribute('src') || '',
  now: now ? now.textContent : null,
  live_tiers: [...document.querySelectorAll('#timeline-list li[data-kind="tier"]')].map((li) => li.dataset.tier),
};
"""


# The timeline, the verdict and the first VLM call, read in one go.
TIMELINE = """
const items = (kind) => [...document.querySelectorAll(`#timeline-list li[data-kind="${kind}"]`)].map((li) => ({
  type: li.dataset.type || '', tier: li.dataset.tier || '', text: li.textContent,
}));
const svg = document.querySelector('#timeline svg');
const call = document.querySelector('#vlm details[data-call="1"]');
return {
  injections: items('injection'),
  detections: items('detection'),
  svg: svg ? svg.textContent : '',
  verdict: document.getElementById('verdict').textContent,
  first_call: call ? call.textContent.trim() : '',
};
"""


def browser_paths() -> tuple[str, str]:
    chromium, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if chromium is None or driver is None:
        pytest.fail("Debian's chromium and chromium-driver are not installed: `make browser` installs them")
    return chromium, driver


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    # The modelled VLM's latency passes in simulated time (12 s or so a plan): a task stays cancellable for seconds.
    env = {"FB_API_KEY": KEY, "FB_MODEL_LATENCY": "modelled"}
    running = Cluster(tmp_path_factory.mktemp("dashboard"), env=env).start()
    try:
        running.wait_healthy()
        yield running
    finally:
        running.stop()


@pytest.fixture(scope="module")
def page(cluster: Cluster) -> Iterator[WebDriver]:
    chromium, driver = browser_paths()
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for arg in BROWSER_ARGS:
        options.add_argument(arg)
    # Both paths given: Selenium Manager, which would look for a driver or a browser to download, never runs.
    browser = webdriver.Chrome(service=Service(driver), options=options)
    try:
        browser.get(f"{cluster.url}/")
        yield browser
    finally:
        browser.quit()


def wait(page: WebDriver, what: str, until: Any, timeout_s: float = WAIT_S) -> Any:
    try:
        return WebDriverWait(page, timeout_s, poll_frequency=POLL_S).until(until)
    except TimeoutException:
        raise AssertionError(f"the page did not show {what} within {timeout_s} s") from None


def test_a_task_submitted_through_the_form_is_followed_to_its_verdict(
    page: WebDriver, cluster: Cluster, tmp_path: Path
) -> None:
    wait(page, "the robot's scenes in the form", lambda p: p.find_element(By.ID, "scene").get_attribute("value"))
    # Before any task: every robot listed, and the idle robot's latest camera frame at once.
    robots = [r["id"] for r in httpx.get(f"{cluster.url}/robots", timeout=5).json()]
    listed = wait(page, "the robots listed", lambda p: p.find_elements(By.CSS_SELECTOR, "#fleet li[data-robot]"))
    assert [li.get_attribute("data-robot") for li in listed] == robots and "idle" in listed[0].text
    wait(page, "the idle robot's camera", lambda p: p.find_element(By.ID, "camera-img").get_attribute("src"))
    assert robots[0] in page.find_element(By.ID, "camera-caption").text
    Select(page.find_element(By.ID, "scene")).select_by_value("block_picking")
    seed = page.find_element(By.ID, "seed")
    seed.clear()
    seed.send_keys("1")
    page.find_element(By.ID, "instruction").send_keys(INSTRUCTION)
    page.find_element(By.ID, "add-anomaly").click()
    Select(page.find_element(By.CSS_SELECTOR, ".inject-row .type")).select_by_value("gripper_slip")
    Select(page.find_element(By.CSS_SELECTOR, ".inject-row .trigger")).select_by_value("on:lifted")

    # Without the key the gateway refuses the task, and the page says why.
    page.find_element(By.ID, "submit").click()
    refusal = wait(page, "the refusal", lambda p: "refused" in (t := p.find_element(By.ID, "form-status").text) and t)
    assert "API key" in refusal
    page.find_element(By.ID, "api-key").send_keys(KEY)
    page.find_element(By.ID, "submit").click()

    # Follow the run as the page shows it, until the task's final record is on the page.
    seen: list[dict[str, Any]] = []

    def final(p: WebDriver) -> bool:
        snap = p.execute_script(SNAPSHOT)
        seen.append(snap)
        return bool(snap["final"])

    wait(page, "the task's final record", final)
    task_id = page.execute_script("return location.hash.slice(1)")
    record = httpx.get(f"{cluster.url}/tasks/{task_id}", timeout=5).json()
    assert record["status"] == "succeeded", record["reason"]
    assert page.find_element(By.ID, "task-status").text == "succeeded"
    listed = page.find_element(By.CSS_SELECTOR, f'#task-list li[data-id="{task_id}"]')
    assert listed.get_attribute("data-status") == "succeeded"

    running = [s for s in seen if s["status"] == "running"]
    frames = {hashlib.sha256(s["frame"].encode()).hexdigest() for s in running if s["frame"]}
    assert len(frames) >= 2, f"the camera image did not change while the task ran ({len(running)} looks)"
    highlighted = {s["now"].strip() for s in running if s["now"]}
    assert highlighted & {'grasp("red_block")', "lift()"}, highlighted  # main's steps, lit as they ran
    assert any(s["live_tiers"] == ["2"] for s in running)  # the expert's decision, on the timeline as it came

    # The timeline: the injection, the tier that handled it (the expert: tier 2), and the referee's verdict. Read in
    # one go, as the page shows it once it is complete: the page redraws the timeline as the last events come, and
    # an element found before a redraw is gone after it.
    def complete(p: WebDriver) -> dict[str, Any] | bool:
        shown = p.execute_script(TIMELINE)
        return shown if shown["injections"] and shown["detections"] and shown["verdict"] else False

    shown = wait(page, "the complete timeline", complete)
    [slip] = [i for i in shown["injections"] if i["type"] == "gripper_slip"]
    assert slip["tier"] == "2" and "tier 2" in slip["text"] and "detected" in slip["text"], slip
    assert "gripper_slip → T2" in shown["svg"]
    [detection] = shown["detections"]
    assert detection["tier"] == "2" and "postcondition lift" in detection["text"], detection
    assert shown["verdict"].startswith("success: red_block lifted"), shown["verdict"]
    assert shown["first_call"].startswith("call 1: offline"), shown["first_call"]

    shot = tmp_path / "dashboard.png"
    assert page.save_screenshot(str(shot)) and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    print(f"screenshot: {shot}")


def test_the_emergency_stop_and_cancel_buttons(page: WebDriver, cluster: Cluster) -> None:
    robot = httpx.get(f"{cluster.url}/robots", timeout=5).json()[0]["id"]

    def estop() -> bool:
        return bool(httpx.get(f"{cluster.url}/robots", timeout=5).json()[0]["estop"]["engaged"])

    def shown(p: WebDriver) -> str | None:
        return p.find_element(By.ID, "robot-state").get_attribute("data-estop")

    # Run alone, the page is fresh: no key given yet (the first test types it), and the button is enabled only once
    # the page knows the robot (announced over its stream).
    key = page.find_element(By.ID, "api-key")
    if not key.get_attribute("value"):
        key.send_keys(KEY)
    wait(page, "a robot to stop", lambda p: p.find_element(By.ID, "estop").is_enabled())
    page.find_element(By.ID, "estop").click()
    wait(page, "the e-stop engaged", lambda p: shown(p) == "engaged")
    assert estop() and "E-STOP ENGAGED" in page.find_element(By.ID, "robot-state").text
    page.find_element(By.ID, "release").click()
    wait(page, "the e-stop released", lambda p: shown(p) == "released")
    assert not estop()

    # A task cancelled from the page as soon as it is shown (a block pick takes seconds).
    page.find_element(By.ID, "instruction").clear()
    page.find_element(By.ID, "instruction").send_keys(INSTRUCTION)
    for remove in page.find_elements(By.CSS_SELECTOR, ".inject-row .remove"):
        remove.click()
    before = page.execute_script("return location.hash")
    page.find_element(By.ID, "submit").click()
    wait(page, "the new task", lambda p: p.execute_script("return location.hash") != before)
    wait(page, "a task that can be cancelled", lambda p: p.find_element(By.ID, "cancel").is_enabled())
    page.find_element(By.ID, "cancel").click()
    wait(page, "the task cancelled", lambda p: p.find_element(By.ID, "task-status").text == "cancelled")
    task_id = page.execute_script("return location.hash.slice(1)")
    assert httpx.get(f"{cluster.url}/tasks/{task_id}", timeout=5).json()["status"] == "cancelled"
    assert robot in page.find_element(By.ID, "camera-caption").text
