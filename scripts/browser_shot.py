"""Screenshot a page in headless Chromium once it shows a given text (Chrome DevTools protocol, no driver).

    python scripts/browser_shot.py URL OUT.png [--wait-for TEXT] [--timeout S] [--width W] [--height H]

Starts `chromium --headless --remote-debugging-port`, opens URL, polls document.body.innerText until it
contains TEXT (or the timeout passes: exit 1), waits for the page to settle, saves a full-page PNG.
"""

from __future__ import annotations

import argparse
import base64
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def browser() -> str | None:
    """The Chromium (or Chrome) executable on PATH, else None."""
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)


class Page:
    """One DevTools websocket to a page: call(method, params) -> result."""

    def __init__(self, ws: object) -> None:
        self.ws = ws
        self.next_id = 0

    def call(self, method: str, **params: object) -> dict:
        """Send one command and wait for its reply (events in between are dropped)."""
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def text(self) -> str:
        """The page's visible text."""
        res = self.call("Runtime.evaluate", expression="document.body ? document.body.innerText : ''",
                        returnByValue=True)
        return str(res.get("result", {}).get("value", ""))


def shoot(url: str, out: Path, wait_for: str | None, timeout: float, width: int, height: int) -> None:
    """Open `url`, wait for `wait_for` in its text, save a full-page screenshot to `out`."""
    exe = browser()
    if exe is None:
        raise SystemExit("error: no chromium on PATH (Debian: apt-get install -y chromium)")
    port = _free_port()
    profile = tempfile.mkdtemp(prefix="md3d-chromium-")
    proc = subprocess.Popen([exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                             f"--remote-debugging-port={port}", f"--user-data-dir={profile}",
                             f"--window-size={width},{height}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                    pages = [t for t in json.load(r) if t.get("type") == "page"]
                if pages:
                    break
            except OSError:
                pass
            if time.time() > deadline:
                raise SystemExit("error: chromium did not start")
            time.sleep(0.3)
        from websockets.sync.client import connect

        with connect(pages[0]["webSocketDebuggerUrl"], max_size=2**28) as ws:
            _capture(Page(ws), url, out, wait_for, timeout, width, height)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        shutil.rmtree(profile, ignore_errors=True)


def _capture(page: Page, url: str, out: Path, wait_for: str | None, timeout: float, width: int, height: int) -> None:
    """Navigate, wait for the text, resize the viewport to the whole page and save it."""
    page.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
    page.call("Page.navigate", url=url)
    end = time.time() + timeout
    while wait_for and wait_for not in page.text():
        if time.time() > end:
            raise SystemExit(f"error: {url} did not show {wait_for!r} within {timeout:g} s")
        time.sleep(0.5)
    time.sleep(2.0)  # videos, plots and images finish drawing
    metrics = page.call("Page.getLayoutMetrics")
    size = metrics.get("cssContentSize") or metrics.get("contentSize")
    full_h = int(min(max(height, size["height"]), 6000))
    page.call("Emulation.setDeviceMetricsOverride", width=width, height=full_h, deviceScaleFactor=1,
              mobile=False)
    time.sleep(1.0)
    shot = page.call("Page.captureScreenshot", format="png", captureBeyondViewport=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(base64.b64decode(shot["data"]))


def main(argv: list[str] | None = None) -> None:
    """Command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url")
    parser.add_argument("out", type=Path)
    parser.add_argument("--wait-for", default=None)
    parser.add_argument("--timeout", type=float, default=300.0)
    parser.add_argument("--width", type=int, default=1400)
    parser.add_argument("--height", type=int, default=1000)
    args = parser.parse_args(argv)
    shoot(args.url, args.out, args.wait_for, args.timeout, args.width, args.height)
    print(args.out, file=sys.stdout)


if __name__ == "__main__":
    main()
