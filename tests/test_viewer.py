"""Tests of the 3D HTML viewer (planner/viewer.py) and ``gaitplan view``.

The page is checked as a person would see it: headless Chromium (Debian's
``chromium`` and ``chromium-driver`` packages, driven by Selenium with
``/usr/bin/chromedriver``, so Selenium Manager downloads nothing) opens the
file with no network, and the tests assert that the console shows no error,
that the 3D canvas is not blank, and that moving the time slider, playing, and
dragging the view change the picture. Without Chromium those tests skip and
say why (``.ci/run`` installs it). One small HyQ trot on ``flat`` is planned
once for the module.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from planner.cli import main
from planner.guide import Guide, find_guide
from planner.plan import Plan, load_plan
from planner.problem import make_problem
from planner.solve import plan as solve_plan
from planner.terrain import load_terrain, terrain_from_dict
from planner.viewer import plan_html, write_html

CHROMIUM = os.environ.get("GAITPLAN_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("GAITPLAN_CHROMEDRIVER", "/usr/bin/chromedriver")
BACKGROUND = (0xF4, 0xF6, 0xF8)  # the scene's clear colour (viewer.js)


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def embedded(page: str) -> dict[str, Any]:
    match = re.search(r'<script type="application/json" id="gaitplan-data">(.*?)</script>', page, re.S)
    assert match, "no embedded plan data"
    return json.loads(match.group(1))  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def flat_plan() -> Plan:
    result = solve_plan(make_problem("flat", "hyq", gait="trot", goal=(0.4, 0.0), footsteps=8))
    assert result.status == "optimal", result.message
    return result


@pytest.fixture(scope="module")
def pitched_plan(flat_plan: Plan) -> Plan:
    """The flat plan with a body that pitches nose up to 20°, rolls and turns a little (for display, not physics)."""
    k = flat_plan.trajectory.n_knots
    traj = replace(flat_plan.trajectory, pitch=np.linspace(0.0, -np.radians(20.0), k),
                   roll=np.linspace(0.0, np.radians(4.0), k), yaw=np.linspace(0.0, 0.3, k), base_position=None)
    return replace(flat_plan, trajectory=traj)


def old_plan_json(plan: Plan) -> dict[str, Any]:
    """The plan's JSON as written before the plans carried roll, pitch and the base position."""
    data = json.loads(plan.to_json())
    for key in ("roll", "pitch", "base_position"):
        data["trajectory"].pop(key, None)
    return data


@pytest.fixture(scope="module")
def infeasible_plan() -> Plan:
    result = solve_plan(make_problem("flat", "hyq", gait="trot", footsteps=4))  # refused by the pre-check
    assert result.trajectory is None
    return result


@pytest.fixture(scope="module")
def flat_guide(flat_plan: Plan) -> Guide:
    """The root guide from the flat plan's start to its goal (what ``--guide auto`` recomputes)."""
    start, goal = flat_plan.start, flat_plan.goal
    return find_guide(load_terrain("flat"), "hyq", (*start["xy"], start["yaw"]), (*goal["xy"], goal["yaw"]))


@pytest.fixture(scope="module")
def pages(flat_plan: Plan, infeasible_plan: Plan, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("view")
    flat = load_terrain("flat")
    return {"plan": write_html(flat_plan, flat, folder / "flat.html"),
            "infeasible": write_html(infeasible_plan, flat, folder / "infeasible.html")}


# ---- the page as text -----------------------------------------------------------------------
def test_page_is_self_contained(flat_plan: Plan) -> None:
    page = plan_html(flat_plan, load_terrain("flat"))
    assert page.startswith("<!DOCTYPE html>")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page, re.I), "the page links out"
    assert not re.search(r"<(link|iframe|img)\b", page, re.I)
    assert "<script src" not in page.lower() and "@import" not in page and "url(" not in page
    assert "default-src 'none'" in page  # the CSP forbids any fetch, so a network call would fail loudly
    assert page.lower().count("</script") == 2  # the data block and the inlined renderer


def test_page_embeds_the_plan_and_the_terrain(flat_plan: Plan) -> None:
    terrain = load_terrain("flat")
    data = embedded(plan_html(flat_plan, terrain))
    assert data["plan"] == json.loads(flat_plan.to_json())
    assert [s["id"] for s in data["surfaces"]] == [s.id for s in terrain.surfaces]
    assert np.allclose(data["surfaces"][0]["vertices"], terrain.surfaces[0].vertices)
    assert sorted(data["step_number"].values()) == list(range(1, 9))
    assert set(data["leg_colors"]) == {"LF", "RF", "LH", "RH"}


def test_page_embeds_the_body_orientation(pitched_plan: Plan) -> None:
    traj = embedded(plan_html(pitched_plan, load_terrain("flat")))["plan"]["trajectory"]
    k = pitched_plan.trajectory.n_knots
    for i, key in enumerate(("roll", "pitch", "yaw")):
        assert np.allclose(traj[key], pitched_plan.trajectory.orientation_rpy()[:, i]) and len(traj[key]) == k
    assert min(traj["pitch"]) < -0.3


def test_script_end_tags_in_the_data_cannot_break_out(flat_plan: Plan) -> None:
    nasty = "</script><script>alert('x')</script><!-- & \u2028"
    terrain = terrain_from_dict({"schema_version": "1", "name": nasty, "surfaces": [
        {"id": "floor", "friction": 0.7, "vertices": [[-1, -1, 0], [2, -1, 0], [2, 1, 0], [-1, 1, 0]]}]})
    plan = replace(flat_plan, message=nasty, terrain=nasty)
    page = plan_html(plan, terrain)
    assert page.lower().count("</script") == 2
    assert "<script>alert" not in page
    assert embedded(page)["plan"]["message"] == nasty  # JSON.parse / json.loads read it back unchanged


def test_infeasible_page_says_why(infeasible_plan: Plan) -> None:
    page = plan_html(infeasible_plan, load_terrain("flat"))
    assert "No motion to show: infeasible" in page
    assert "plan more footsteps" in page
    assert embedded(page)["plan"]["trajectory"] is None


def test_cli_view_writes_the_page(flat_plan: Plan, tmp_path: Path) -> None:
    plan_path = flat_plan.write(tmp_path / "walk.json")
    code, out, err = run(["view", str(plan_path)])
    assert code == 0, err
    page = (tmp_path / "walk.html").read_text()
    assert embedded(page)["plan"]["footsteps"] == json.loads(flat_plan.to_json())["footsteps"]
    assert str(tmp_path / "walk.html") in out
    code, out, err = run(["view", str(plan_path), "flat", "-o", str(tmp_path / "deep" / "v.html")])
    assert code == 0, err
    assert (tmp_path / "deep" / "v.html").exists()


def test_cli_view_unbundled_terrain_names_the_plan_file(flat_plan: Plan, tmp_path: Path) -> None:
    data = json.loads(flat_plan.to_json())
    data["terrain"] = "backyard"
    plan_path = tmp_path / "backyard_plan.json"
    plan_path.write_text(json.dumps(data))
    code, out, err = run(["view", str(plan_path)])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "backyard_plan.json" in err and "'backyard' is not a bundled terrain" in err and "gaitplan view" in err


def test_page_with_a_guide_embeds_its_path_and_footholds(flat_plan: Plan, flat_guide: Guide) -> None:
    page = plan_html(flat_plan, load_terrain("flat"), guide=flat_guide)
    data = embedded(page)
    g = data["guide"]
    assert len(g["com"]) == len(flat_guide) == len(g["yaw"]) > 2
    assert np.allclose(g["com"], flat_guide.com_m, atol=1e-6, rtol=0)
    assert np.allclose(g["yaw"], flat_guide.yaw_rad, atol=1e-6, rtol=0)
    for k, leg in enumerate(("LF", "RF", "LH", "RH")):
        feet = g["footholds"][leg]
        assert len(feet) == len(flat_guide)
        for got, want in zip(feet, flat_guide.footholds_m[:, k], strict=True):
            assert got is None if not np.all(np.isfinite(want)) else np.allclose(got, want, atol=1e-6, rtol=0)
    assert data["plan"] == json.loads(flat_plan.to_json())  # the plan is embedded as without a guide
    for control in ('id="opt-guide"', 'id="opt-guide-heading"', 'id="opt-guide-feet"', "guide path", "guide footholds"):
        assert control in page
    assert page.lower().count("</script") == 2


def test_page_without_a_guide_has_no_guide_layer(flat_plan: Plan, flat_guide: Guide) -> None:
    terrain = load_terrain("flat")
    page = plan_html(flat_plan, terrain)
    assert "guide" not in embedded(page)
    assert 'id="opt-guide' not in page and "guide path" not in page
    assert plan_html(flat_plan, terrain, guide=None) == page


def test_cli_view_with_a_guide_file(flat_plan: Plan, flat_guide: Guide, tmp_path: Path) -> None:
    plan_path = flat_plan.write(tmp_path / "walk.json")
    guide_path = flat_guide.write(tmp_path / "walk_guide.json")
    code, out, err = run(["view", str(plan_path), "--guide", str(guide_path), "-o", str(tmp_path / "v.html")])
    assert code == 0, err
    g = embedded((tmp_path / "v.html").read_text())["guide"]
    assert len(g["com"]) == len(flat_guide)
    assert np.allclose(g["com"], flat_guide.com_m, atol=1e-5, rtol=0)  # the file keeps 5 decimals


@pytest.mark.parametrize("command", ["view", "plot"])
def test_cli_broken_guide_file_is_exit_2_naming_the_file(flat_plan: Plan, tmp_path: Path, command: str) -> None:
    plan_path = flat_plan.write(tmp_path / "walk.json")
    broken = tmp_path / "broken_guide.json"
    broken.write_text('{"schema": "gaitplan-guide", "poses": [')
    not_a_guide = tmp_path / "not_a_guide.json"
    not_a_guide.write_text(json.dumps({"schema": "something-else"}))
    for bad in (broken, not_a_guide, tmp_path / "missing_guide.json"):
        code, out, err = run([command, str(plan_path), "--guide", str(bad)])
        assert code == 2 and out == "", err
        assert err.count("\n") == 1 and "Traceback" not in err and err.startswith("gaitplan: error: ")
        assert bad.name in err
    assert not (tmp_path / "walk.html").exists() and not (tmp_path / "walk.png").exists()


def test_cli_guide_auto(flat_plan: Plan, flat_guide: Guide, tmp_path: Path) -> None:
    """``--guide auto`` recomputes a long-course plan's guide; other plans are refused, naming the plan file."""
    plan_path = flat_plan.write(tmp_path / "short.json")
    code, out, err = run(["view", str(plan_path), "--guide", "auto"])
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "short.json" in err and "not a long-course plan" in err and "--guide GUIDE.json" in err
    # a plan whose stats say long_course (the flat plan relabelled: its guide is the one find_guide gives)
    data = json.loads(flat_plan.to_json())
    data["stats"].update({"long_course": True, "guide_length_m": flat_guide.length_m})
    long_path = tmp_path / "long.json"
    long_path.write_text(json.dumps(data))
    code, out, err = run(["view", str(long_path), "--guide", "auto"])
    assert code == 0 and err == "", err
    g = embedded((tmp_path / "long.html").read_text())["guide"]
    assert np.allclose(g["com"], flat_guide.com_m, atol=1e-6, rtol=0)
    data["stats"]["guide_length_m"] = flat_guide.length_m + 1.0  # not the guide it was planned along: a warning
    long_path.write_text(json.dumps(data))
    code, out, err = run(["view", str(long_path), "--guide", "auto"])
    assert code == 0 and "warning" in err and "long.json" in err and err.count("\n") == 1


def test_cli_view_of_an_infeasible_plan_exits_1(infeasible_plan: Plan, tmp_path: Path) -> None:
    plan_path = infeasible_plan.write(tmp_path / "none.json")
    code, out, err = run(["view", str(plan_path)])
    assert code == 1, err
    assert "no motion" in out and (tmp_path / "none.html").exists()


# ---- the page in a browser ------------------------------------------------------------------
def _browser_missing() -> str | None:
    for path, package in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not (os.path.isfile(path) and os.access(path, os.X_OK)):
            return (f"{path} not found: install Debian's {package} package "
                    "(apt-get install chromium chromium-driver; .ci/run does) to run the browser tests")
    if shutil.which("true") is None:  # pragma: no cover - a very odd machine
        return "no POSIX tools"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[dev]')"
    return None


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    reason = _browser_missing()
    if reason:
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--no-first-run", "--disable-default-apps", "--disable-extensions",
                "--host-resolver-rules=MAP * ~NOTFOUND",  # no name resolves: the page must need no network
                "--window-size=1280,900", "--force-device-scale-factor=1"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()


def open_page(driver: Any, path: Path) -> None:
    driver.get(path.as_uri())
    deadline = time.monotonic() + 10
    while driver.execute_script("return document.body && document.body.dataset.ready") != "1":
        assert time.monotonic() < deadline, f"the page never finished drawing; console: {driver.get_log('browser')}"
        time.sleep(0.05)


def errors(driver: Any) -> list[dict[str, Any]]:
    return [e for e in driver.get_log("browser") if e.get("level") in ("SEVERE", "ERROR")]


def canvas_pixels(driver: Any, element_id: str = "scene") -> np.ndarray:
    """The canvas as an (h, w, 3) uint8 array, from a screenshot of the element (what a person sees)."""
    from PIL import Image

    png = driver.find_element("id", element_id).screenshot_as_png
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def changed_fraction(a: np.ndarray, b: np.ndarray) -> float:
    assert a.shape == b.shape
    return float(np.mean(np.any(np.abs(a.astype(int) - b.astype(int)) > 8, axis=-1)))


def test_console_errors_are_captured(browser: Any, pages: dict[str, Path]) -> None:
    """The check below is not vacuous: an error the page logs does reach the test."""
    open_page(browser, pages["plan"])
    errors(browser)  # drain
    browser.execute_script("console.error('probe from the test')")
    assert any("probe from the test" in e["message"] for e in errors(browser))


def test_page_draws_without_errors_and_offline(browser: Any, pages: dict[str, Path]) -> None:
    open_page(browser, pages["plan"])
    assert errors(browser) == []
    # nothing was fetched: no script, style, image or font came from anywhere
    assert browser.execute_script("return performance.getEntriesByType('resource').length") == 0
    pixels = canvas_pixels(browser)
    h, w, _ = pixels.shape
    assert w > 600 and h > 300
    off_background = np.any(np.abs(pixels.astype(int) - BACKGROUND) > 12, axis=-1)
    assert off_background.mean() > 0.05, "the 3D canvas is blank"
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50, "the canvas is (nearly) a single colour"
    colors = {tuple(int(c) for c in px) for px in pixels.reshape(-1, 3)[::7]}
    leg_blue, leg_red = (0x1F, 0x77, 0xB4), (0xD6, 0x27, 0x28)
    for leg_colour in (leg_blue, leg_red):  # footholds of LF and RF are drawn in their colours
        assert any(max(abs(a - b) for a, b in zip(c, leg_colour, strict=True)) < 10 for c in colors)
    readout = browser.find_element("id", "t-readout").text
    assert readout.startswith("t = 0.00 s /")


def test_moving_the_slider_changes_the_picture(browser: Any, pages: dict[str, Path]) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    open_page(browser, pages["plan"])
    before = canvas_pixels(browser)
    strip_before = canvas_pixels(browser, "gait")
    slider = browser.find_element("id", "time")
    width = slider.size["width"]
    # a person clicks two thirds along the slider, then drags the thumb a little further
    ActionChains(browser).move_to_element_with_offset(slider, int(width * 0.17), 0).click_and_hold() \
        .move_by_offset(int(width * 0.05), 0).release().perform()
    value = float(slider.get_attribute("value"))
    duration = browser.execute_script("return window.gaitplanViewer.state().duration")
    assert 0.55 * duration < value < 0.85 * duration
    after = canvas_pixels(browser)
    assert changed_fraction(before, after) > 0.002, "the slider moved but the 3D picture did not change"
    assert changed_fraction(strip_before, canvas_pixels(browser, "gait")) > 0  # the time cursor moved
    assert browser.find_element("id", "t-readout").text.startswith(f"t = {value:.2f} s")
    # the keyboard steps one knot
    browser.find_element("tag name", "body").send_keys("\ue014")  # arrow right
    # the key event is handled asynchronously: wait for it (a loaded machine lags) rather than race it
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(browser, 10).until(lambda b: float(slider.get_attribute("value")) > value)
    assert float(slider.get_attribute("value")) > value
    assert errors(browser) == []


def test_play_animates_and_pause_stops(browser: Any, pages: dict[str, Path]) -> None:
    open_page(browser, pages["plan"])
    before = canvas_pixels(browser)
    play = browser.find_element("id", "play")
    play.click()
    time.sleep(0.6)
    state = browser.execute_script("return window.gaitplanViewer.state()")
    assert state["playing"] and state["t"] > 0.2
    play.click()
    paused = browser.execute_script("return window.gaitplanViewer.state()")
    assert not paused["playing"] and "Play" in play.text
    assert changed_fraction(before, canvas_pixels(browser)) > 0.002
    time.sleep(0.2)
    assert browser.execute_script("return window.gaitplanViewer.state().t") == paused["t"]
    assert errors(browser) == []


def test_dragging_orbits_the_view(browser: Any, pages: dict[str, Path]) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    open_page(browser, pages["plan"])
    scene = browser.find_element("id", "scene")
    before = canvas_pixels(browser)
    ActionChains(browser).move_to_element(scene).click_and_hold().move_by_offset(120, 40).release().perform()
    assert changed_fraction(before, canvas_pixels(browser)) > 0.01
    browser.execute_script("document.getElementById('reset-view').click()")
    time.sleep(0.1)
    assert changed_fraction(before, canvas_pixels(browser)) < 0.001  # reset view is the starting view
    assert errors(browser) == []


def test_infeasible_page_in_the_browser(browser: Any, pages: dict[str, Path]) -> None:
    open_page(browser, pages["infeasible"])
    assert errors(browser) == []
    banner = browser.find_element("css selector", ".banner")
    assert banner.is_displayed() and "infeasible" in banner.text
    assert not browser.find_element("id", "time").is_enabled()
    assert not browser.find_element("id", "play").is_enabled()
    pixels = canvas_pixels(browser)
    assert np.any(np.abs(pixels.astype(int) - BACKGROUND) > 12, axis=-1).mean() > 0.05  # the terrain is drawn


def test_a_page_with_a_guide_renders(browser: Any, flat_plan: Plan, flat_guide: Guide, tmp_path: Path) -> None:
    page = write_html(flat_plan, load_terrain("flat"), tmp_path / "guided.html", guide=flat_guide)
    open_page(browser, page)
    assert errors(browser) == []
    assert browser.execute_script("return window.gaitplanViewer.guide()") == {"poses": len(flat_guide),
                                                                              "shown": True}
    with_guide = canvas_pixels(browser)

    def magenta(pixels: np.ndarray) -> int:  # the guide's hue, also blended over the terrain (not the forces' purple)
        r, g, b = (pixels[..., i].astype(int) for i in range(3))
        return int(np.sum((r > b) & (b > g + 40) & (r > g + 60)))

    assert magenta(with_guide) > 30, "the guide's colour is not in the picture"
    for box in ("opt-guide", "opt-guide-heading", "opt-guide-feet"):  # the toggles hide the layer
        browser.find_element("id", box).click()
    browser.execute_script("window.gaitplanViewer.setTime(0)")
    assert browser.execute_script("return window.gaitplanViewer.guide().shown") is False
    without = canvas_pixels(browser)
    assert changed_fraction(with_guide, without) > 0.0002
    assert magenta(without) < magenta(with_guide) / 4
    assert errors(browser) == []


def test_a_stored_plan_file_renders_the_same(browser: Any, flat_plan: Plan, tmp_path: Path) -> None:
    """What the service serves: plan_html of a plan read back from its JSON file."""
    stored = load_plan(flat_plan.write(tmp_path / "stored.json"))
    page = tmp_path / "stored.html"
    page.write_text(plan_html(stored, load_terrain("flat")), encoding="utf-8")
    open_page(browser, page)
    assert errors(browser) == []
    assert browser.execute_script("return window.gaitplanViewer.state().knots") == flat_plan.trajectory.n_knots


def test_a_pitched_plan_renders_its_orientation(browser: Any, pitched_plan: Plan, tmp_path: Path) -> None:
    page = write_html(pitched_plan, load_terrain("flat"), tmp_path / "pitched.html")
    open_page(browser, page)
    assert errors(browser) == []
    traj = pitched_plan.trajectory
    k = traj.n_knots - 1
    browser.execute_script(f"window.gaitplanViewer.setTime({float(traj.time[k])})")
    body = browser.execute_script("return window.gaitplanViewer.body()")
    assert body["pitch"] == pytest.approx(traj.pitch[k]) and body["roll"] == pytest.approx(traj.roll[k])
    readout = browser.find_element("id", "state-readout").text
    assert f"pitch {np.degrees(traj.pitch[k]):.1f}°" in readout and "roll 4.0°" in readout
    assert f"yaw {np.degrees(0.3):.1f}°" in readout
    # the trunk is pitched nose up: its front corners are higher than its hind ones, by the pitch
    hips = {leg: np.array(p) for leg, p in body["hips"].items()}
    front, hind = 0.5 * (hips["LF"] + hips["RF"]), 0.5 * (hips["LH"] + hips["RH"])
    axis = front - hind
    assert np.arcsin(-axis[2] / np.linalg.norm(axis)) == pytest.approx(traj.pitch[k], abs=1e-6)
    assert np.arctan2(axis[1], axis[0]) == pytest.approx(0.3, abs=1e-6)
    left, right = 0.5 * (hips["LF"] + hips["LH"]), 0.5 * (hips["RF"] + hips["RH"])
    side = left - right  # positive roll (about the body's +x) raises the left side
    assert np.arcsin(side[2] / np.linalg.norm(side)) == pytest.approx(
        np.arcsin(np.cos(traj.pitch[k]) * np.sin(traj.roll[k])), abs=1e-6)
    # halfway between two knots the angles are interpolated
    browser.execute_script(f"window.gaitplanViewer.setTime({float(traj.time[k - 1] + traj.time[k]) / 2})")
    body = browser.execute_script("return window.gaitplanViewer.body()")
    assert body["pitch"] == pytest.approx(0.5 * (traj.pitch[k - 1] + traj.pitch[k]))
    assert errors(browser) == []


def test_an_old_plan_without_roll_and_pitch_renders(browser: Any, flat_plan: Plan, tmp_path: Path) -> None:
    data = old_plan_json(flat_plan)
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    old = load_plan(path)
    assert old.trajectory.roll is None and old.trajectory.pitch is None
    page = tmp_path / "old.html"
    html = plan_html(old, load_terrain("flat"))
    # plan_html writes roll and pitch (as 0); embed the old JSON itself, to check the page's own fallback
    html = html.replace(re.search(r'id="gaitplan-data">(.*?)</script>', html, re.S).group(1),
                        json.dumps({**embedded(html), "plan": data}).replace("<", "\\u003c"))
    page.write_text(html, encoding="utf-8")
    assert "pitch" not in embedded(page.read_text())["plan"]["trajectory"]
    open_page(browser, page)
    assert errors(browser) == []
    assert "roll 0.0°, pitch 0.0°, yaw 0.0°" in browser.find_element("id", "state-readout").text
    body = browser.execute_script("return window.gaitplanViewer.body()")
    assert body["pitch"] == 0 and body["roll"] == 0
