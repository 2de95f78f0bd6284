"""Screenshots of MLflow's UI in a real headless Chromium, for the README (docs/img/).

    python docs/ui_screenshots.py --ui http://127.0.0.1:5123 --experiment 1 --out docs/img

Start the UI first (``evo-ued ui --port 5123``). Chromium is driven through its DevTools protocol
(stdlib only: a minimal WebSocket client) so that the page can be prepared the way a returning user
sees it: MLflow 3.18's assistant side panel, which a fresh browser profile opens on first load, is
marked as already shown and closed (its localStorage keys) before the pages are loaded.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
# MLflow's useLocalStorage hook stores JSON under "<key>_v<version>".
QUIET_ASSISTANT = {"mlflow.assistant.fab.autoOpenedOnFirstLoad_v1": "true", "mlflow.assistant.panelOpen_v1": "false",
                   "mlflow.assistant.panelOpen": "false"}


class DevTools:
    """One page target over a WebSocket (RFC 6455 client frames are masked; the server's are not)."""

    def __init__(self, ws_url: str) -> None:
        host_port, path = ws_url[len("ws://"):].split("/", 1)
        host, port = host_port.split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=300)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET /{path} HTTP/1.1\r\nHost: {host_port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
        response = b""
        while b"\r\n\r\n" not in response:
            response += self.sock.recv(4096)
        if b" 101 " not in response.split(b"\r\n", 1)[0]:
            raise RuntimeError(f"DevTools handshake failed: {response[:200]!r}")
        self.buf = response.split(b"\r\n\r\n", 1)[1]
        self.next_id = 0

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise RuntimeError("DevTools connection closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def _frame(self) -> bytes:
        payload = b""
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            payload += self._read(n)
            if b0 & 0x80:  # FIN
                return payload

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        data = json.dumps({"id": self.next_id, "method": method, "params": params}).encode()
        mask = os.urandom(4)
        n = len(data)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
                                if n < 65536 else bytes([0x80 | 127]) + struct.pack(">Q", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))
        while True:
            msg = json.loads(self._frame())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})


def shoot(ui: str, shots: dict[str, str], width: int = 1600, height: int = 1450, wait: float = 25.0) -> dict[str, bytes]:
    """PNG bytes per name, each page given ``wait`` seconds to load its charts."""
    port = 9333
    profile = tempfile.mkdtemp(prefix="chromium-")
    proc = subprocess.Popen(["chromium", *FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}",
                             f"--remote-debugging-port={port}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                    pages = [t for t in json.load(r) if t["type"] == "page"]
                if pages:
                    break
            except OSError:
                pass
            time.sleep(0.2)
        for _ in range(300):  # the UI may still be starting
            try:
                with urllib.request.urlopen(f"{ui}/health", timeout=2):
                    break
            except OSError:
                time.sleep(1)
        page = DevTools(pages[0]["webSocketDebuggerUrl"])
        page.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        page.call("Page.navigate", url=ui)
        time.sleep(5)
        sets = ";".join(f"localStorage.setItem({k!r}, {v!r})" for k, v in QUIET_ASSISTANT.items())
        page.call("Runtime.evaluate", expression=sets)
        out = {}
        for name, path in shots.items():
            page.call("Page.navigate", url=ui + path)
            # Until the charts are drawn (plotly's SVG roots), at most ``wait`` seconds.
            deadline = time.monotonic() + wait
            time.sleep(8)
            while time.monotonic() < deadline:
                probe = "document.querySelectorAll('.main-svg').length + ':' + document.querySelectorAll('img').length"
                state = page.call("Runtime.evaluate", expression=probe)["result"].get("value", "0:0")
                if name.startswith("ui-charts") and int(state.split(":")[0]) >= 8:
                    time.sleep(5)
                    break
                if not name.startswith("ui-charts") and time.monotonic() > deadline - wait + 15:
                    break
                time.sleep(2)
            out[name] = base64.b64decode(page.call("Page.captureScreenshot", format="png")["data"])
        return out
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ui", default="http://127.0.0.1:5123")
    ap.add_argument("--experiment", default="1")
    ap.add_argument("--out", default="docs/img")
    ap.add_argument("--wait", type=float, default=25.0)
    ns = ap.parse_args()
    from evo_ued.tracking.uiview import VIEW_ID

    exp = f"/#/experiments/{ns.experiment}/runs?viewStateShareKey={VIEW_ID}"
    shots = shoot(ns.ui, {"ui-runs-accel-dr.png": exp, "ui-charts-accel-dr.png": exp + "&compareRunsMode=CHART"},
                  wait=ns.wait)
    for name, png in shots.items():
        Path(ns.out, name).write_bytes(png)
        print(Path(ns.out, name))


if __name__ == "__main__":
    main()
