"""``jaxposture view`` in a real browser: headless Chromium (the system's package) driven by
playwright, WebGL in SwiftShader. The page draws the Fig. 5 arm and it moves; a slider moved on
the page changes the server's parameter; the target moved through the server-side handle is
followed by the end-effector; the server listens on loopback only, and stops cleanly.

Skips, saying why, where no Chromium is installed (``.ci/run`` installs Debian's).
"""

import contextlib
import io
import shutil
import socket
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import jaxposture as jp
from jaxposture import scenarios

app = pytest.importorskip("jaxposture.viewer.app", reason="viser is not installed")

CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser")) if p), None)
FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
WIDTH, HEIGHT = 1000, 700
FIG5 = Path(jp.__file__).parent / "scenes" / "fig5_static.toml"


def wait_for(condition, timeout=20.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="module")
def viewer():
    handle = app.serve(scenarios.load(FIG5), port=0)  # the clock starts when the page opens
    yield handle
    handle.stop()


def _listening_addresses(port: int) -> set[str]:
    """The local IPv4 addresses with a socket listening on ``port``, from /proc/net/tcp (Linux)."""
    table = Path("/proc/net/tcp")
    if not table.exists():
        return set()
    found = set()
    for line in table.read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hex_port = local.split(":")
        if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
            found.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
    return found


def _other_addresses() -> set[str]:
    """This machine's IPv4 addresses other than loopback (the default route's source, the host name's)."""
    found = set()
    with contextlib.suppress(OSError):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.connect(("192.0.2.1", 9))  # no packet is sent: this only picks the route
            found.add(probe.getsockname()[0])
    with contextlib.suppress(OSError):
        found |= {i[4][0] for i in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)}
    return {a for a in found if not a.startswith("127.") and a != "0.0.0.0"}


def test_the_server_listens_on_loopback_only_by_default(viewer):
    assert viewer.server.get_host() == "127.0.0.1"
    with urllib.request.urlopen(f"http://127.0.0.1:{viewer.port}/", timeout=10) as page:
        assert page.status == 200 and b"<html" in page.read().lower()
    listening = _listening_addresses(viewer.port)
    assert listening in (set(), {"127.0.0.1"}), listening
    for address in _other_addresses():  # this machine's other addresses refuse the connection
        with pytest.raises(OSError):
            socket.create_connection((address, viewer.port), timeout=2).close()


def _blue_pixels(png: bytes) -> int:
    """Pixels of the arm's blue in a screenshot (the arm is drawn (40, 110, 200), shaded)."""
    import matplotlib.image

    rgb = (matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3] * 255).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return int(np.sum((b > 150) & (b - r > 60) & (b - g > 20)))


ARM_PIXELS = 500  # blue pixels of a drawn arm in the scene's clip


def _settled_screenshot(page, viewer, clip, timeout=15.0) -> bytes:
    """A screenshot once the server has sent a few frames of the (paused) state and the page has
    drawn the arm: Chromium's software WebGL can lag the frames by seconds on a loaded 2-core
    machine (CI once saw 114 blue pixels 0.3 s after the frames). After ``timeout`` the last
    screenshot is returned, and the caller's check fails on it."""
    frames = viewer.frames
    wait_for(lambda: viewer.frames > frames + 3, what="frames to be sent")
    time.sleep(0.3)
    shot = page.screenshot(clip=clip)
    deadline = time.monotonic() + timeout
    while _blue_pixels(shot) <= ARM_PIXELS and time.monotonic() < deadline:
        time.sleep(0.3)
        shot = page.screenshot(clip=clip)
    return shot


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium installed (apt-get install chromium; .ci/run does)")
def test_the_page_draws_the_arm_moving_and_steers_the_server(viewer):
    from playwright.sync_api import sync_playwright

    scene_only = {"x": 0, "y": 150, "width": int(0.68 * WIDTH), "height": HEIGHT - 150}  # not the control panel
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        browser = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=FLAGS, viewport={"width": WIDTH, "height": HEIGHT}
        )
        try:
            page = browser.new_page()
            page.goto(viewer.url)
            page.wait_for_selector("canvas", timeout=30_000)
            wait_for(lambda: viewer.steps > 20, what="the live clock to start with the page")
            page.locator("label", has_text="d_s").first.wait_for(timeout=30_000)
            # Software WebGL draws slowly: each screenshot is taken paused, 0.8 s of the episode apart.
            viewer.press("reset")
            viewer.press("pause")
            first = _settled_screenshot(page, viewer, scene_only)
            joints = viewer.live.arm.joints.copy()
            steps = viewer.steps
            viewer.press("play")
            wait_for(lambda: viewer.steps > steps + 80, what="80 steps")
            viewer.press("pause")
            second = _settled_screenshot(page, viewer, scene_only)
            assert _blue_pixels(first) > ARM_PIXELS and _blue_pixels(second) > ARM_PIXELS, "the arm is drawn"
            assert first != second, "the drawing moves"
            assert not np.allclose(viewer.live.arm.joints, joints), "the arm moves"

            # A slider moved from the page: typed into its number box, as a user does.
            label = page.locator("label", has_text="d_s").first
            row = label.locator("xpath=ancestor::div[.//input[not(@type='hidden')]][1]")
            box = row.locator("input:not([type='hidden'])").first
            box.fill("1.25")
            box.press("Enter")
            wait_for(lambda: viewer.live.arm.values["safe_distance"] == 1.25, what="d_s to reach the server")
            assert float(viewer.live.arm.params.safe_distance) == pytest.approx(1.25)

            # The target moved through the server-side handle: the end-effector follows it.
            goal = viewer.live.end_effector() + np.array([-2.0, -1.5])
            viewer.press("play")
            viewer.drag_target(goal)
            wait_for(
                lambda: np.linalg.norm(viewer.live.end_effector() - goal) < 1e-2,
                what="the end-effector to reach the dragged target",
            )
            assert not viewer.live.readout()["following_path"]
            before = viewer.frames
            wait_for(lambda: viewer.frames > before + 3, what="the page to be redrawn")
            assert page.locator("text=following the dragged target").count() == 1
        finally:
            browser.close()


def test_the_viewer_stops_cleanly():
    handle = app.serve(scenarios.load(FIG5), port=0, playing=True)
    port = handle.port
    wait_for(lambda: handle.steps > 5, what="steps")
    handle.stop()
    handle.stop()  # idempotent
    assert not handle._thread.is_alive()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=2).close()


def test_the_live_controls_reach_the_state():
    handle = app.serve(scenarios.load(FIG5), port=0, playing=False)
    try:
        handle.press("step")
        handle.press("step")
        assert handle.live.k == 2 and not handle.playing
        handle.choose_method("pseudoinverse")
        assert handle.live.arm.name == "pseudoinverse"
        assert handle.sliders["safe_distance"].value == pytest.approx(handle.live.arm.values["safe_distance"])
        handle.choose_ghost("posture")
        assert handle.live.ghost.name == "posture" and handle.ghost.visible
        handle.choose_ghost("none")
        assert handle.live.ghost is None and not handle.ghost.visible
        handle.press("reset")
        assert handle.live.k == 0
    finally:
        handle.stop()


def test_the_replay_is_scrubbed_and_played(tmp_path):
    from jaxposture import episode, viewer

    scenario = scenarios.load(FIG5)
    result = episode.simulate(scenario)
    np.savez_compressed(tmp_path / "trajectory.npz", **result.arrays)
    handle = app.serve(viewer.load(tmp_path / "trajectory.npz"), port=0)
    try:
        handle.seek(300)
        assert handle.timeline.value == 300 and handle.replay.frame(handle.position).step == 300
        assert "step 300/800" in handle.readout.content
        handle.speed = 4.0
        handle.press("play")
        wait_for(lambda: handle.position > 320, what="playback")
        handle.seek(799)
        wait_for(lambda: not handle.playing, what="playback to stop at the end")
        assert handle.position == 800 and "step 800/800" in handle.readout.content
    finally:
        handle.stop()
