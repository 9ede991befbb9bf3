"""The HTML report opened in a real browser: headless Chromium (Debian's ``chromium`` package),
driven over the Chrome DevTools Protocol with ``websocket-client``; nothing is downloaded.

Asserts no console error or uncaught exception, every image decoded (naturalWidth > 0), the key
sections present (the horizon section with its figures), and that at phone width (390 px) the page does not scroll sideways (wide tables
scroll inside their own box). A screenshot is written beside the report. Where Chromium is not
installed the test is skipped with that reason (shown in the test summary: ``-rs``).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from qpbench_husky.report.build import SECTION_ANCHORS, write_report
from report_support import horizon_inputs, report_inputs

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--remote-debugging-port=0", "--remote-allow-origins=*", "--window-size=390,844")


def _chromium() -> str | None:
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)


class _DevTools:
    """A minimal DevTools-protocol client over one page's websocket."""

    def __init__(self, ws_url: str) -> None:
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=30, suppress_origin=True)
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.next_id:
                assert "error" not in msg, f"{method}: {msg['error']}"
                return msg.get("result", {})
            self.events.append(msg)

    def wait_for(self, method: str, timeout_s: float = 30.0) -> None:
        end = time.monotonic() + timeout_s
        while not any(e.get("method") == method for e in self.events):
            assert time.monotonic() < end, f"no {method} within {timeout_s} s"
            self.events.append(json.loads(self.ws.recv()))

    def evaluate(self, expression: str) -> Any:
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        assert "exceptionDetails" not in result, result
        return result["result"]["value"]


def _launch(binary: str, profile_dir: Path) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([binary, *CHROMIUM_FLAGS, f"--user-data-dir={profile_dir}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    port_file = profile_dir / "DevToolsActivePort"
    end = time.monotonic() + 30
    while not (port_file.exists() and port_file.read_text().strip()):
        if proc.poll() is not None or time.monotonic() > end:
            proc.kill()
            pytest.fail(f"chromium did not start (exit {proc.poll()})")
        time.sleep(0.1)
    port = int(port_file.read_text().split()[0])
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as resp:
        pages = [t for t in json.load(resp) if t.get("type") == "page"]
    return proc, pages[0]["webSocketDebuggerUrl"]


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("browser_report")
    # with a small horizon sweep, so that the horizon section holds its tables and figures too
    write_report([*report_inputs(tmp_path_factory), *horizon_inputs(tmp_path_factory)], out)
    return out


def test_report_html_in_headless_chromium(report_dir: Path, tmp_path: Path) -> None:
    binary = _chromium()
    if binary is None:
        pytest.skip("Chromium is not installed (apt-get install -y chromium); report.html was not opened in a "
                    "browser")
    proc, ws_url = _launch(binary, tmp_path / "profile")
    try:
        dt = _DevTools(ws_url)
        for domain in ("Page", "Runtime", "Log"):
            dt.call(f"{domain}.enable")
        dt.call("Emulation.setDeviceMetricsOverride", width=390, height=844, deviceScaleFactor=1, mobile=True)
        dt.call("Page.navigate", url=(report_dir / "report.html").resolve().as_uri())
        dt.wait_for("Page.loadEventFired")
        images = dt.evaluate("Promise.all([...document.images].map(i => i.decode().then(() => 0, () => 0)))"
                             ".then(() => [...document.images].map(i => [i.alt, i.naturalWidth]))")
        sections = dt.evaluate("[...document.querySelectorAll('section[id]')].map(s => s.id)")
        horizon_images = dt.evaluate("document.querySelectorAll('section#horizon img').length")
        toc = dt.evaluate("[...document.querySelectorAll('nav a')].map(a => a.getAttribute('href'))")
        widths = dt.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
        shot = dt.call("Page.captureScreenshot", format="png", captureBeyondViewport=False)
        time.sleep(0.2)  # let late console messages arrive
        dt.ws.settimeout(0.5)
        try:
            while True:
                dt.events.append(json.loads(dt.ws.recv()))
        except Exception as exc:  # noqa: BLE001 -- the websocket times out once no event is left
            assert "timed out" in str(exc).lower() or type(exc).__name__.endswith("Timeout"), exc
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    import base64

    png = base64.b64decode(shot["data"])
    (report_dir / "screenshot_390px.png").write_bytes(png)
    assert png.startswith(b"\x89PNG") and len(png) > 10_000
    errors = [e for e in dt.events if e.get("method") == "Runtime.exceptionThrown"
              or (e.get("method") == "Runtime.consoleAPICalled" and e["params"]["type"] == "error")
              or (e.get("method") == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")]
    assert errors == []
    assert len(images) >= 9 and all(width > 0 for _, width in images), images
    assert list(SECTION_ANCHORS) == sections
    assert horizon_images >= 2, "the horizon section shows its figures"
    assert toc == [f"#{a}" for a in SECTION_ANCHORS]
    assert widths[0] <= widths[1] + 1, f"page scrolls sideways at phone width: {widths}"
