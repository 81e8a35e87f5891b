"""Screenshots of a web page with headless Chromium, waiting until the page shows something.

Chromium's own ``--screenshot`` fires at the page's load event, long before Rerun's web
viewer has fetched its wasm and data, so this drives Chromium over the DevTools protocol on
a pipe (``--remote-debugging-pipe``: fd 3 in, fd 4 out, NUL-separated JSON) instead; that
needs no websocket library.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable

import numpy as np
from PIL import Image

# Software rendering (no GPU here), and no traffic to Google (this machine's network is closed).
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
)


def chromium_path() -> str | None:
    """The chromium executable, or None when it is not installed."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


class _DevTools:
    """A minimal DevTools-protocol client over Chromium's debugging pipe."""

    def __init__(self, width: int, height: int) -> None:
        cmd_r, self._cmd_w = os.pipe()
        self._rep_r, rep_w = os.pipe()
        self._profile = tempfile.mkdtemp(prefix="racesim-chromium-")

        def wire_pipes() -> None:  # runs in the child, before exec
            os.dup2(cmd_r, 3)
            os.dup2(rep_w, 4)

        self.proc = subprocess.Popen(
            [chromium_path(), *CHROMIUM_FLAGS, f"--user-data-dir={self._profile}",
             f"--window-size={width},{height}", "--remote-debugging-pipe", "about:blank"],
            preexec_fn=wire_pipes, pass_fds=(3, 4),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(cmd_r)
        os.close(rep_w)
        self._buf = b""
        self._id = 0

    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._id += 1
        msg: dict = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                chunk = os.read(self._rep_r, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"chromium closed the pipe during {method}")
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def close(self) -> None:
        try:
            self.call("Browser.close")
            self.proc.wait(timeout=10)
        except (RuntimeError, OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        finally:
            os.close(self._cmd_w)
            os.close(self._rep_r)
            shutil.rmtree(self._profile, ignore_errors=True)


def screenshot_when(url: str, ready: Callable[[np.ndarray], bool], *, width: int = 1400,
                    height: int = 900, wait_s: float = 60.0, poll_s: float = 2.0) -> np.ndarray:
    """Open ``url`` and return an RGB screenshot as soon as ``ready(image)`` holds.

    Gives up after ``wait_s`` seconds and returns the last screenshot (the caller's
    assertion then says what it lacks); this bounds the wait, it is not a timing check.
    """
    tools = _DevTools(width, height)
    try:
        target = tools.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = tools.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"]
        tools.call("Emulation.setDeviceMetricsOverride",
                   {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
                   session)
        tools.call("Page.navigate", {"url": url}, session)
        deadline = time.monotonic() + wait_s
        while True:
            time.sleep(poll_s)
            png = base64.b64decode(tools.call("Page.captureScreenshot", {"format": "png"},
                                              session)["data"])
            image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
            if ready(image) or time.monotonic() > deadline:
                return image
    finally:
        tools.close()
