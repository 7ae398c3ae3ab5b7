"""Screenshot of the served web viewer in headless Chromium, driven over the DevTools pipe.

``python tests/dashboard_screenshot.py docs/dashboard.png [--drilling]`` runs a
router, ``cell dashboard --serve`` as an operator would, publishes the scripted
hexapod run (and the drilling run; tests/dashboard_sequence.py), opens the viewer in headless
Chromium on localhost and saves what it shows. The DevTools protocol goes over
``--remote-debugging-pipe`` (file descriptors 3 and 4), so nothing but Debian's
``chromium`` is needed.

``python tests/dashboard_screenshot.py docs/dashboard.png --rrd runs/<run>/recording.rrd``
instead replays a real run's recording (``cell execute tasks/hexapod.xml --yes`` saves one)
with ``rerun --serve-web`` on localhost and screenshots that.
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Browser:
    """A headless Chromium with one page, spoken to through the DevTools pipe."""

    def __init__(self, width: int, height: int) -> None:
        executable = chromium()
        if executable is None:
            raise RuntimeError("no chromium on PATH: apt-get install -y chromium")
        self._profile = tempfile.mkdtemp(prefix="cell-chromium-")
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()

        def fds() -> None:  # Chromium reads commands on fd 3 and answers on fd 4
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        self.process = subprocess.Popen(
            [
                chromium() or "chromium",
                *CHROMIUM_FLAGS,
                f"--user-data-dir={self._profile}",
                f"--window-size={width},{height}",
                "--remote-debugging-pipe",
                "about:blank",
            ],
            pass_fds=(3, 4),
            preexec_fn=fds,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buffer = b""
        self._id = 0
        self._session: str | None = None
        self.size = (width, height)

    def call(self, method: str, params: dict | None = None, timeout_s: float = 120.0) -> dict:
        self._id += 1
        message: dict = {"id": self._id, "method": method, "params": params or {}}
        if self._session is not None and not method.startswith(("Target.", "Browser.")):
            message["sessionId"] = self._session
        os.write(self._to_chrome, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while True:
            while b"\0" in self._buffer:
                raw, self._buffer = self._buffer.split(b"\0", 1)
                answer = json.loads(raw)
                if answer.get("id") == self._id:
                    if "error" in answer:
                        raise RuntimeError(f"chromium {method}: {answer['error']}")
                    return answer.get("result", {})
            ready, _, _ = select.select([self._from_chrome], [], [], deadline - time.monotonic())
            if not ready:
                raise TimeoutError(f"chromium did not answer {method} within {timeout_s} s")
            chunk = os.read(self._from_chrome, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed its DevTools pipe")
            self._buffer += chunk

    def open(self, url: str) -> None:
        target = self.call("Target.createTarget", {"url": url})["targetId"]
        self._session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        width, height = self.size
        self.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
        )

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"})["data"])

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout_s=10.0)
            self.process.wait(10.0)
        except (RuntimeError, TimeoutError, subprocess.TimeoutExpired):
            self.process.kill()
            self.process.wait()
        shutil.rmtree(self._profile, ignore_errors=True)


def wait_for_screenshot(
    browser: Browser, done: Callable[[bytes], bool], timeout_s: float, every_s: float = 5.0
) -> bytes:
    """Screenshots every ``every_s`` until ``done`` accepts one and the view has stopped
    changing (the viewer has loaded everything); the last one at the timeout."""
    deadline = time.monotonic() + timeout_s
    previous = None
    while True:
        time.sleep(every_s)
        image = browser.screenshot()
        if done(image) and previous is not None and _same(previous, image):
            return image
        if time.monotonic() > deadline:
            return image
        previous = image


def _same(a: bytes, b: bytes) -> bool:
    """Fewer than 0.2 % of the pixels differ (the viewer's latency counter may tick)."""
    import cv2
    import numpy as np

    first, second = (cv2.imdecode(np.frombuffer(x, np.uint8), cv2.IMREAD_COLOR) for x in (a, b))
    if first is None or second is None or first.shape != second.shape:
        return False
    return float(np.any(first != second, axis=2).mean()) < 0.002


@contextmanager
def served_dashboard(grpc_port: int, web_port: int) -> Iterator[tuple[str, str]]:
    """A router and ``cell dashboard --serve`` on it; yields (bus endpoint, viewer URL)."""
    import zenoh

    from cell.bus import free_endpoint, make_config

    endpoint = free_endpoint()
    router = zenoh.open(make_config(mode="router", listen=[endpoint], multicast_scouting=False))
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    dashboard = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "cell",
            "dashboard",
            "--connect",
            endpoint,
            "--serve",
            "--grpc-port",
            str(grpc_port),
            "--web-port",
            str(web_port),
            "--name",
            "screenshot",
        ],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert dashboard.stdout is not None
        for line in dashboard.stdout:
            if line.startswith("cell dashboard: ready"):
                break
        else:
            raise RuntimeError("cell dashboard exited before it was ready")
        url = f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp://127.0.0.1:{grpc_port}/proxy"
        yield endpoint, url
    finally:
        dashboard.terminate()
        dashboard.wait(20)
        router.close()


def record_and_screenshot(
    out: Path,
    *,
    grpc_port: int,
    web_port: int,
    size: tuple[int, int] = (1600, 900),
    drilling: bool = False,
) -> bytes:
    """Serve the dashboard, play the scripted hexapod run (and the drilling run) into it,
    screenshot the viewer once it has drawn everything."""
    from dashboard_sequence import CellScript, drill_run, hexapod_run, publish

    from cell.bus import open_session
    from cell.protocol import DeviceId

    script = CellScript(seed=1)
    hexapod_run(script)
    if drilling:
        drill_run(script)
    with (
        served_dashboard(grpc_port, web_port) as (endpoint, url),
        open_session(
            mode="client", connect=[endpoint], name="controller", multicast_scouting=False
        ) as bus,
    ):
        bus.wait_for(DeviceId("dashboard", "screenshot"), 20.0)
        publish(bus, script.steps, speed=4.0)
        browser = Browser(*size)
        try:
            browser.open(url)
            image = wait_for_screenshot(browser, shows_the_cell, timeout_s=120.0)
        finally:
            browser.close()
    out.write_bytes(image)
    return image


def screenshot_recording(
    rrd: Path, out: Path, *, grpc_port: int, web_port: int, size: tuple[int, int] = (1600, 900)
) -> bytes:
    """Replay a saved recording with ``rerun --serve-web`` on localhost and screenshot it."""
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if rerun is None:
        raise RuntimeError("no rerun viewer next to this Python: pip install rerun-sdk")
    viewer = subprocess.Popen(
        [
            rerun,
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--port",
            str(grpc_port),
            "--web-viewer-port",
            str(web_port),
            str(rrd),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # the rerun script starts the viewer binary as a child
    )
    try:
        time.sleep(3.0)  # the viewer's HTTP and gRPC servers come up
        if viewer.poll() is not None:
            raise RuntimeError(f"rerun --serve-web {rrd} exited with {viewer.returncode}")
        browser = Browser(*size)
        try:
            url = f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp://127.0.0.1:{grpc_port}/proxy"
            browser.open(url)
            image = wait_for_screenshot(browser, shows_the_cell, timeout_s=120.0)
        finally:
            browser.close()
    finally:
        with suppress(ProcessLookupError):
            os.killpg(viewer.pid, signal.SIGTERM)
        viewer.wait(20)
    out.write_bytes(image)
    return image


def shows_the_cell(png: bytes) -> bool:
    """Whether the viewer has drawn the scene: the tracker beam's green among many colours."""
    import cv2
    import numpy as np

    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        return False
    b, g, r = (image[..., i].astype(int) for i in range(3))
    beam_green = (abs(r - 60) < 30) & (abs(g - 190) < 30) & (abs(b - 110) < 30)
    colours = len(np.unique(image.reshape(-1, 3)[::7], axis=0))
    return int(beam_green.sum()) > 50 and colours > 200


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "dashboard.png"
    drilling = "--drilling" in sys.argv[2:]
    if "--rrd" in sys.argv[2:]:
        rrd = Path(sys.argv[sys.argv.index("--rrd") + 1])
        image = screenshot_recording(rrd, out, grpc_port=19876, web_port=19090)
    else:
        image = record_and_screenshot(out, grpc_port=19876, web_port=19090, drilling=drilling)
    print(f"{out}: {len(image)} bytes, scene drawn: {shows_the_cell(image)}")


if __name__ == "__main__":
    main()
