"""kuka-cell view end to end: sim_node, perception_node and agent_node as processes with the bundled Kuka models,
the view as a fourth, its page loaded in headless Chromium (Debian's) while it runs; then the data it served,
read back from the recording it saved, must hold both cameras, both reconstructions, the plots, the episode
events and the 3D scene."""
from __future__ import annotations

import contextlib
import os
import shutil
import sys
import time
from pathlib import Path

import pytest
from helpers import free_port, rrd_rows
from PIL import Image
from playwright.sync_api import sync_playwright

from cell_apps.graph import data_uri, viewer_url, visual_loop
from cell_apps.view_address import plain_address
from cell_base.processes import log_tail, start_logged, stop_all

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ENOUGH = 10  # rows of each camera, reconstruction, plot and scene entity before the screenshot


@contextlib.contextmanager
def viewer_page(url: str, seconds: float):
    """``url`` loading in headless Chromium (within ``seconds``, while the view's web server starts): the viewer
    compiles and starts in the browser while the test goes on."""
    from playwright.sync_api import Error

    assert Path(CHROMIUM).exists(), "Debian's chromium is missing: scripts/setup.sh installs it (as root)"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--use-angle=swiftshader",
                                                                     "--enable-unsafe-swiftshader"])
        page = browser.new_page(viewport=VIEWPORT)
        end = time.monotonic() + seconds
        while True:
            try:
                page.goto(url)
                break
            except Error:  # the web server is not up yet
                assert time.monotonic() < end, f"the view's page did not load within {seconds} s: {url}"
                page.wait_for_timeout(500)
        try:
            yield page
        finally:
            browser.close()


def screenshot_until(page, path: Path, missing, seconds: float) -> None:
    """Screenshots of ``page`` to ``path`` until ``missing(path)`` is empty, at most ``seconds`` (the last one stays).
    In software GL on a loaded machine a frame can take long: a screenshot that times out is taken again."""
    from playwright.sync_api import TimeoutError as ScreenshotTimeout

    end = time.monotonic() + seconds
    while True:
        try:
            page.screenshot(path=str(path), timeout=60_000)
            if not missing(path):
                return
        except ScreenshotTimeout:
            pass
        assert time.monotonic() < end, f"not drawn within {seconds} s: {path.exists() and missing(path)}"
        page.wait_for_timeout(1000)


def colours(image: Image.Image) -> int:
    return len(image.convert("RGB").getcolors(1 << 24) or [])


VIEWPORT = {"width": 1400, "height": 900}
# cell_apps.view.layout at VIEWPORT: image panels in three rows (cameras, reconstructions, goals) of two in
# the left half, the scene above the plots and the events in the right half; each box inside a panel's title bar
# and borders. An empty panel ("No data available") has about 220 colours, a drawn camera image over 2,000, the
# empty scene's grid about 10 and the drawn arm over 1,000.
ROWS = {"cameras": (60, 310), "reconstruction": (340, 590), "goal": (620, 870)}
PANELS = {f"{kind} {cam}": ((x0, y0, x1, y1), 1000) for kind, (y0, y1) in ROWS.items()
          for cam, (x0, x1) in (("camera_xz", (5, 345)), ("camera_yz", (355, 695)))}
PANELS["scene"] = ((705, 60, 1395, 310), 500)
"""Panel -> (its box in the screenshot, the colours that mean it is drawn)."""


def empty_panels(path: Path) -> dict[str, int]:
    """Panel -> colours, for each panel of the screenshot still empty (an empty dict: all drawn)."""
    image = Image.open(path)
    got = {name: colours(image.crop(box)) for name, (box, _) in PANELS.items()}
    return {name: n for name, n in got.items() if n < PANELS[name][1]}


WANTED = {"cameras/camera_xz", "cameras/camera_yz", "reconstruction/camera_xz", "reconstruction/camera_yz",
          "plots/latent_distance", "plots/reward", "scene/robot/lbr_iiwa_link_7", "scene/blocks", "scene/goal",
          "scene/gripper"}


@pytest.fixture
def live_view(tmp_path):
    ns, web, grpc = f"/view{os.getpid()}", free_port(), free_port()
    specs = visual_loop("kuka", max_steps=20)
    # episode after episode while the page loads, at 10 steps/s: a lockstep loop takes both cores from the browser
    specs[0].parameters.update(auto_reset=True, mode="realtime", rate_hz=10.0)
    specs[2].parameters["mode"] = "realtime"
    procs = [start_logged(s.command(ns), tmp_path / f"{s.name}.log") for s in specs]
    end = time.monotonic() + 180.0  # the view joins a loop that reaches goals (the agent's start takes a while)
    while "(at the goal)" not in (tmp_path / "agent_node.log").read_text():
        assert time.monotonic() < end and all(p.poll() is None for p in procs), \
            "\n".join(log_tail(p.log_path, 6) for p in procs)
        time.sleep(1.0)
    rrd = tmp_path / "view.rrd"
    procs.append(start_logged([sys.executable, "-m", "cell_apps.view", "--world", "kuka", "--no-browser",
                               "--save", str(rrd), "--web-port", str(web), "--grpc-port", str(grpc),
                               "--ros-args", "-r", f"__ns:={ns}"], tmp_path / "view.log"))
    try:
        yield procs, rrd, plain_address(web)  # the address as README.md prints it (with this test's port)
    finally:
        stop_all(procs, timeout=15.0)


def test_the_view_shows_cameras_reconstructions_plots_events_and_the_scene(live_view, tmp_path):
    procs, rrd, url = live_view
    logs = lambda: "\n".join(f"--- {p.log_path.name}\n{log_tail(p.log_path, 6)}" for p in procs)  # noqa: E731
    shot = tmp_path / "view.png"
    with viewer_page(url, 60.0) as page:  # the page loads while the view takes the loop's data
        end = time.monotonic() + 180.0
        while not (rrd.exists() and recorded(rrd_rows(rrd))):
            assert time.monotonic() < end, (dict(rrd_rows(rrd)) if rrd.exists() else "no recording", logs())
            assert all(p.poll() is None for p in procs), logs()
            time.sleep(2.0)
        # the loop has given the view all it must show: stopping it leaves the cores to the browser's software GL
        # (the view goes on serving what it took)
        loop, view = procs[:-1], procs[-1]
        stop_all(loop, timeout=15.0)
        assert view.poll() is None, logs()
        # until every camera, reconstruction and goal image and the scene is on screen: the viewer takes the
        # data it lags behind (tens of seconds in software GL) after the loop stops
        screenshot_until(page, shot, empty_panels, 240.0)
    if os.environ.get("KUKA_CELL_VIEW_SCREENSHOT"):  # where a person wants to look at it
        shutil.copy(shot, os.environ["KUKA_CELL_VIEW_SCREENSHOT"])
    stop_all(procs, timeout=15.0)
    got = rrd_rows(rrd)
    assert recorded(got), dict(got)


def recorded(rows) -> bool:
    """The recording holds enough of every entity the page must show, and an episode's event."""
    return all(rows[e] >= ENOUGH for e in WANTED) and rows["events"] >= 1


def test_the_foxglove_layout_names_only_the_contracts_topics():
    """docs/foxglove/kuka_cell.json: valid JSON, every panel of its layout configured (and every configured one
    placed), and every topic it reads one the cell publishes (in the root namespace)."""
    import json

    from helpers import REPO

    from cell_base.ros import contract
    layout = json.loads((REPO / "docs" / "foxglove" / "kuka_cell.json").read_text())

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
    topics = []
    for config in layout["configById"].values():
        topics += [config["imageMode"]["imageTopic"]] if "imageMode" in config else []
        topics += list(config.get("topics", {})) + [p["value"].split(".")[0] for p in config.get("paths", [])]
        topics += [config["topicPath"]] if "topicPath" in config else []
    assert topics and {t.lstrip("/") for t in topics} <= set(contract.TOPICS), topics


def test_the_plain_address_sends_the_browser_to_the_viewer_of_the_views_data(tmp_path):
    """``http://127.0.0.1:<web port>/`` (the README's address) answers with a redirect to rerun's viewer with the
    view's data server as its source; rerun's viewer without one shows its welcome page only."""
    import re
    import urllib.request

    web, grpc = free_port(), free_port()
    proc = start_logged([sys.executable, "-m", "cell_apps.view", "--world", "kuka", "--vae", "none", "--no-browser",
                         "--web-port", str(web), "--grpc-port", str(grpc)], tmp_path / "view.log")
    try:
        end = time.monotonic() + 60.0
        while "the view is at" not in (tmp_path / "view.log").read_text():
            assert time.monotonic() < end and proc.poll() is None, log_tail(proc.log_path, 20)
            time.sleep(0.2)
        printed = re.search(r"the view is at (\S+)", (tmp_path / "view.log").read_text()).group(1)
        assert printed == plain_address(web)

        class NoFollow(urllib.request.HTTPRedirectHandler):
            def redirect_request(self, *args, **kwargs):
                return None

        with pytest.raises(urllib.error.HTTPError) as answer:
            urllib.request.build_opener(NoFollow).open(printed, timeout=10)
        assert answer.value.code == 302
        target = answer.value.headers["Location"]
        inner = int(re.match(r"http://127\.0\.0\.1:(\d+)/\?url=", target).group(1))
        assert target == viewer_url(inner, data_uri(grpc)) and inner != web
        with urllib.request.urlopen(printed, timeout=30) as page:  # followed: rerun's viewer page
            assert page.status == 200 and b"<html" in page.read(2000).lower()
    finally:
        stop_all([proc], timeout=15.0)


def test_the_scene_draws_the_robot_of_robot_description_at_its_tf_poses(tmp_path):
    """The view's Scene (no ROS): the URDF that sim_node publishes gives every link's meshes and boxes, logged
    once; each tf message then moves the links (at the image rate), and no line stands in for the arm."""
    import rerun as rr

    from cell_apps.robot_model import rpy_quaternion, visuals
    from cell_apps.view import Scene
    from kuka_sim.frames import body_urdf, link_frames
    from kuka_sim.worlds import make_cell

    cell = make_cell()
    try:
        cell.reset(seed=5)
        urdf = body_urdf(cell.client, cell.robot_body())
        poses = [{f.name: (f.position, f.orientation) for f in link_frames(cell.client, cell.robot_body())}]
        cell.step([0.05, 0.0, -0.05, 0.0])
        poses.append({f.name: (f.position, f.orientation) for f in link_frames(cell.client, cell.robot_body())})
    finally:
        cell.close()
    parts = visuals(urdf)
    assert {v.link for v in parts} >= {f"lbr_iiwa_link_{i}" for i in range(8)}
    assert all(v.mesh is None or v.mesh.is_file() for v in parts) and any(v.box for v in parts)
    rec = rr.RecordingStream("kuka_cell_test")
    rec.save(str(tmp_path / "scene.rrd"))
    scene = Scene("kuka", None, [rec], image_rate=10.0)
    scene.robot(urdf)
    for k in range(20):  # 20 tf messages 0.05 s apart: the robot moves at 10 per second of sim time
        scene.frames(0.05 * k, poses[k % 2])
    rec.flush()
    rows = rrd_rows(tmp_path / "scene.rrd")
    assert rows["scene/robot/lbr_iiwa_link_7"] == 10 and rows["scene/arm"] == 0
    assert sum(n for e, n in rows.items() if e.startswith("scene/robot/") and "/visual_" in e) >= 2 * len(parts)
    import numpy as np
    from scipy.spatial.transform import Rotation
    for rpy in ((0.3, -0.2, 1.1), (np.pi, 0.0, -np.pi / 2)):
        assert np.allclose(rpy_quaternion(*rpy), Rotation.from_euler("xyz", rpy).as_quat())
    with pytest.raises(ValueError, match="not a URDF"):
        visuals("<robot")
