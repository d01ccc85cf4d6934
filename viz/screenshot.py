"""Screenshot a recording in the web viewer with headless Chromium (for docs): ``python -m viz.screenshot``.

    python -m viz.screenshot episode.rrd docs/viewer.png --wait 40 --step 120

Serves the recording with the pinned viewer (as `python -m viz.play --web`), opens it in headless
Chromium (software WebGL: ``--use-gl=swiftshader --enable-unsafe-swiftshader``) over the DevTools
protocol, waits for the viewer to load and render, and saves a PNG. ``--virtual-time-budget`` is
not enough here: the viewer's wasm loads outside virtual time, so a real wait is used. Needs
``chromium`` (``apt-get install -y chromium``) and the ``websockets`` package.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from viz.play import check_recording, viewer_command, web_address

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars",
]


def _get_json(url: str, timeout: float = 30.0) -> object:
    end = time.time() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return json.loads(r.read())
        except OSError:
            if time.time() > end:
                raise
            time.sleep(0.3)


def _wait_http(url: str, timeout: float = 30.0) -> None:
    end = time.time() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            if time.time() > end:
                raise RuntimeError(f"the web viewer did not answer at {url}") from None
            time.sleep(0.3)


async def _capture(ws_url: str, page: str, out: Path, width: int, height: int, wait: float,
                   keys: list[str]) -> None:
    import websockets

    async with websockets.connect(ws_url, max_size=64 * 2**20) as ws:
        ids = iter(range(1, 10**6))

        async def call(method: str, **params: object) -> dict:
            i = next(ids)
            await ws.send(json.dumps({"id": i, "method": method, "params": params}))
            while True:
                msg = json.loads(await ws.recv())
                if msg.get("id") == i:
                    return msg.get("result", {})

        await call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        await call("Page.enable")
        await call("Page.navigate", url=page)
        await asyncio.sleep(wait)
        for key in keys:  # e.g. "ArrowLeft" steps the time cursor back one step in the viewer
            for kind in ("keyDown", "keyUp"):
                await call("Input.dispatchKeyEvent", type=kind, key=key, code=key,
                           windowsVirtualKeyCode={"ArrowLeft": 37, "ArrowRight": 39, "Space": 32}.get(key, 0))
            await asyncio.sleep(0.05)
        if keys:
            await asyncio.sleep(3)
        shot = await call("Page.captureScreenshot", format="png")
        out.write_bytes(base64.b64decode(shot["data"]))


def screenshot(recording: Path, out: Path, width: int = 1600, height: int = 1000, wait: float = 40.0,
               port: int = 9090, grpc_port: int = 9876, devtools_port: int = 9222, keys: list[str] | None = None) -> Path:
    """Saves a PNG of ``recording`` in the web viewer to ``out``."""
    check_recording(recording)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if chromium is None:
        raise RuntimeError("chromium not found; install it (apt-get install -y chromium)")
    viewer = subprocess.Popen(viewer_command(recording, True, "127.0.0.1", port, grpc_port),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    profile = tempfile.mkdtemp(prefix="viz-chromium-")
    browser = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                f"--remote-debugging-port={devtools_port}", f"--window-size={width},{height}",
                                "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_http(f"http://127.0.0.1:{port}/")
        targets = _get_json(f"http://127.0.0.1:{devtools_port}/json/list")
        page = next(t for t in targets if t.get("type") == "page")  # type: ignore[union-attr]
        out.parent.mkdir(parents=True, exist_ok=True)
        asyncio.run(_capture(page["webSocketDebuggerUrl"], web_address("127.0.0.1", port, grpc_port), out, width,
                             height, wait, keys or []))
    finally:
        for proc in (browser, viewer):
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        shutil.rmtree(profile, ignore_errors=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m viz.screenshot", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=1000)
    p.add_argument("--wait", type=float, default=40.0, help="seconds to let the viewer load and render")
    p.add_argument("--port", type=int, default=9090)
    p.add_argument("--grpc-port", type=int, default=9876)
    p.add_argument("--devtools-port", type=int, default=9222)
    p.add_argument("--back", type=int, default=0, help="press ArrowLeft this many times (step the cursor back)")
    a = p.parse_args(argv)
    try:
        screenshot(a.recording, a.out, a.width, a.height, a.wait, a.port, a.grpc_port, a.devtools_port,
                   ["ArrowLeft"] * a.back)
    except (ValueError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
