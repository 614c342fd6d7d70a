"""Regenerate figures/viewer.png: `jaxposture view` on the Fig. 5 scene, in headless Chromium.

python experiments/viewer_screenshot.py [--chromium PATH]

The live arm (the paper's method, blue) and a pseudoinverse ghost (orange, red on contact) at
step 160 of the path, where the ghost has hit an obstacle (its first contact is step 154) and the
paper's method passes. Needs the test extra (viser, playwright) and a Chromium (Debian's package).
"""

import argparse
import shutil
import sys
import tempfile
import time

from _common import ROOT

from jaxposture import scenarios
from jaxposture.viewer import FIG5, app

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
STEPS = 160

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--chromium", default=shutil.which("chromium") or shutil.which("chromium-browser"))
args = parser.parse_args()
if not args.chromium:
    sys.exit("no Chromium found: apt-get install chromium, or pass --chromium PATH")

from playwright.sync_api import sync_playwright  # noqa: E402 - only once a browser is known

viewer = app.serve(scenarios.load(FIG5), port=0, ghost="pseudoinverse", playing=False)
try:
    for _ in range(STEPS):
        viewer.press("step")
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        browser = p.chromium.launch_persistent_context(
            profile, executable_path=args.chromium, headless=True, args=FLAGS, viewport={"width": 1200, "height": 760}
        )
        page = browser.new_page()
        page.goto(viewer.url)
        page.wait_for_selector("canvas", timeout=60_000)
        page.locator("label", has_text="d_s").first.wait_for(timeout=60_000)
        time.sleep(3)
        page.add_style_tag(content=".mantine-Notification-root { display: none !important; }")  # "software WebGL"
        time.sleep(1)
        out = ROOT / "figures" / "viewer.png"
        page.screenshot(path=str(out))
        browser.close()
    print(f"figures/{out.name}")
finally:
    viewer.stop()
