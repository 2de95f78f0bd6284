"""Screenshots of MLflow's UI in a real headless Chromium, for docs/ui.md (docs/img/), and a colour check.

    python docs/ui_screenshots.py --ui http://127.0.0.1:5123 --experiment 1 --out docs/img

Start the UI first (``evo-ued ui --port 5123 --no-browser``). Needs Debian's ``chromium``. Besides the
pictures it checks what a user sees (exit status 1 and the reason when a check fails):

- every variant of the experiment has its own run colour (the runs' ``mlflow.runColor`` tags, read
  over MLflow's REST API), different from every other variant's;
- the charts page draws each run's line in that colour: the plotly traces' stroke colours, and the
  screenshot's pixels, where every run colour must cover at least ``MIN_PIXELS`` pixels;
- the runs table shows the variant, seed, updates and held-out solved columns.

``--check-only`` checks without writing the pictures.

Chromium is driven through its DevTools protocol
(stdlib only: a minimal WebSocket client) so that the page can be prepared the way a returning user
sees it:

- MLflow 3.18's assistant side panel, which a fresh browser profile opens on first load, is marked as
  already shown and closed (its localStorage keys) and the page is then *reloaded*: the app reads
  those keys once, when it starts, so setting them in a running page changes nothing.
- Each saved view ("evo-ued curves", then "evo-ued levels") is opened by its share key and made the
  browser's own view with the banner's "Override saved view" button, as a user does once; its pages
  are then shot without the share key, so without MLflow's "You're viewing a shared view" banner.
- A page is shot only when it is drawn: no spinner or skeleton left, every image loaded, the
  expected number of plotly charts with their lines (or of level images shown), and two probes in a
  row agree.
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
QUIET_ASSISTANT = {"mlflow.assistant.fab.autoOpenedOnFirstLoad_v1": "true", "mlflow.assistant.panelOpen_v1": "false"}
OVERRIDE = "Override saved view"  # the shared-view banner's button (MLflow 3.18)
TRAINING = "workflowType=machine_learning"  # MLflow 3.18's model-training layout (else: GenAI's)
MIN_PIXELS = 20  # pixels of a run's own colour in the charts screenshot: its line is drawn
COLUMNS = ("variant", "seed", "perf/updates", "eval/mean/solved_rate")  # the runs table must show these
# The stroke colours of the plotly lines drawn on the page, and the runs table's header texts.
STROKES = """JSON.stringify(Array.from(document.querySelectorAll('.js-plotly-plot .scatterlayer path.js-line'))
  .map(p => getComputedStyle(p).stroke).filter(c => c && c !== 'none'))"""
HEADERS = """JSON.stringify(Array.from(document.querySelectorAll('[role=columnheader]')).map(h => h.innerText.trim()))"""

# The page's state as JSON: what is still loading, what is drawn. A chart counts once plotly has drawn
# its SVG and at least one line or marker in it.
PROBE = """JSON.stringify({
  ready: document.readyState,
  busy: document.querySelectorAll('[role=progressbar], [aria-busy=true], [class*=spinner], [class*=Spinner],'
    + ' [data-testid*=spinner], [class*=skeleton], [class*=Skeleton], [data-testid*=skeleton]').length,
  charts: Array.from(document.querySelectorAll('.js-plotly-plot')).filter(
    p => p.querySelector('.scatterlayer path.js-line, .scatterlayer path.point')).length,
  images: Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).length,
  shown: Array.from(document.images).filter(i => i.complete && i.naturalWidth >= 64).length,
  rows: document.querySelectorAll('[role=row]').length,
  banner: document.body.innerText.includes("You're viewing a shared view"),
  assistant: !!document.querySelector('[data-component-id^="mlflow.assistant.chat_panel"]'),
})"""
CLICK = """(() => { const b = Array.from(document.querySelectorAll('button')).find(b => b.innerText.trim() === %s);
  if (b) b.click(); return !!b; })()"""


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


def _probe(page: DevTools) -> dict:
    return json.loads(page.call("Runtime.evaluate", expression=PROBE)["result"]["value"])


def _load(page: DevTools, url: str, reload: bool = True) -> None:
    """Open ``url`` as a fresh document: a navigation that changes only the #fragment stays in the
    running app (which read localStorage when it started), so the page leaves the app first."""
    if reload:
        page.call("Page.navigate", url="about:blank")
    page.call("Page.navigate", url=url)
    time.sleep(1)
    deadline = time.monotonic() + 60
    while _probe(page)["ready"] != "complete" and time.monotonic() < deadline:
        time.sleep(0.5)


def _wait_drawn(page: DevTools, charts: int, images: int, wait: float) -> dict:
    """Poll until nothing is loading and ``charts`` charts and ``images`` level images are drawn (both 0:
    a table with rows), twice in a row; RuntimeError after ``wait`` seconds, with what was missing."""
    deadline = time.monotonic() + wait
    last: dict | None = None
    while True:
        state = _probe(page)
        drawn = (state["charts"] >= charts and state["shown"] >= images) if charts or images else state["rows"] > 1
        done = state["ready"] == "complete" and not state["busy"] and not state["images"] and drawn
        if done and state == last:
            return state
        if time.monotonic() > deadline:
            raise RuntimeError(f"page not drawn after {wait:.0f} s (wanted {charts} charts, {images} images): {state}")
        last = state if done else None
        time.sleep(1.5)


def _open_view(page: DevTools, runs: str, view: str, wait: float) -> None:
    """Open the saved view by its share key and make it this browser's own view (no banner afterwards)."""
    _load(page, f"{runs}?{TRAINING}&viewStateShareKey={view}")
    deadline = time.monotonic() + wait
    while not _probe(page)["banner"]:
        if time.monotonic() > deadline:
            raise RuntimeError(f"the saved view {view!r} did not open (no shared-view banner)")
        time.sleep(1)
    if not page.call("Runtime.evaluate", expression=CLICK % json.dumps(OVERRIDE))["result"]["value"]:
        raise RuntimeError(f"no {OVERRIDE!r} button on the shared-view banner")
    time.sleep(2)  # MLflow writes the view to localStorage in an effect after the click


def shoot(ui: str, experiment: str, shots: dict[str, tuple[str, str, int, int]], width: int = 1600,
          height: int = 1450, wait: float = 120.0, seen: dict | None = None) -> dict[str, bytes]:
    """PNG bytes per name; ``shots`` maps a name to (saved view id, page path, charts and level images it
    must show drawn), grouped by view in the order given. ``seen`` gets, per (name, "strokes" or
    "headers"), the plotly lines' stroke colours and the table's column headers on that page."""
    seen = {} if seen is None else seen
    port = 9333
    profile = tempfile.mkdtemp(prefix="chromium-")
    proc = subprocess.Popen(["chromium", *FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}",
                             f"--remote-debugging-port={port}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    page: DevTools | None = None
    try:
        pages: list[dict] = []
        for _ in range(100):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                    pages = [t for t in json.load(r) if t["type"] == "page"]
                if pages:
                    break
            except OSError:
                pass
            time.sleep(0.2)
        if not pages:
            raise RuntimeError("chromium opened no page for DevTools")
        for _ in range(300):  # the UI may still be starting
            try:
                with urllib.request.urlopen(f"{ui}/health", timeout=2):
                    break
            except OSError:
                time.sleep(1)
        page = DevTools(pages[0]["webSocketDebuggerUrl"])
        page.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        _load(page, ui + "/", reload=False)  # localStorage belongs to the UI's origin: be on it first
        sets = ";".join(f"localStorage.setItem({k!r}, {v!r})" for k, v in QUIET_ASSISTANT.items())
        page.call("Runtime.evaluate", expression=sets)
        runs = f"{ui}/#/experiments/{experiment}/runs"
        out = {}
        opened = None
        for name, (view, path, charts, images) in shots.items():
            if view != opened:
                _open_view(page, runs, view, wait)
                opened = view
            _load(page, f"{runs}?{TRAINING}{path}")  # the reload also drops the "view overridden" notification
            state = _wait_drawn(page, charts, images, wait)
            if state["banner"] or state["assistant"]:
                raise RuntimeError(f"{name}: the page still shows {'the banner' if state['banner'] else 'the assistant'}")
            out[name] = base64.b64decode(page.call("Page.captureScreenshot", format="png")["data"])
            for probe, expression in (("strokes", STROKES), ("headers", HEADERS)):
                seen[(name, probe)] = json.loads(page.call("Runtime.evaluate", expression=expression)["result"]["value"])
            print(f"{name}: {state}")
        return out
    except RuntimeError as e:
        if page is None:
            raise
        # What the page showed when it failed, to see why.
        shot = Path(profile, "failed.png")
        shot.write_bytes(base64.b64decode(page.call("Page.captureScreenshot", format="png")["data"]))
        raise RuntimeError(f"{e} (the page then: {shot})") from None
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def run_colours(ui: str, experiment: str) -> dict[str, dict[str, str]]:
    """variant -> {run name: its mlflow.runColor} of the experiment's runs, over MLflow's REST API."""
    req = urllib.request.Request(f"{ui}/api/2.0/mlflow/runs/search", method="POST",
                                 data=json.dumps({"experiment_ids": [experiment], "max_results": 1000}).encode(),
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        runs = json.load(r).get("runs", [])
    out: dict[str, dict[str, str]] = {}
    for run in runs:
        tags = {t["key"]: t["value"] for t in run["data"].get("tags", [])}
        out.setdefault(tags.get("variant", "?"), {})[tags.get("mlflow.runName", run["info"]["run_id"])] = \
            tags.get("mlflow.runColor", "")
    return out


def _rgb(colour: str) -> tuple[int, int, int]:
    """'#rrggbb' or 'rgb(r, g, b)' as a tuple."""
    if colour.startswith("#"):
        return int(colour[1:3], 16), int(colour[3:5], 16), int(colour[5:7], 16)
    r, g, b = (int(float(x)) for x in colour[colour.index("(") + 1:colour.index(")")].split(",")[:3])
    return r, g, b


def pixels_of(png: bytes, colours: list[str], tolerance: int = 6) -> dict[str, int]:
    """How many pixels of the picture have each colour (each channel within ``tolerance``)."""
    import io

    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return {c: int((np.abs(img - np.array(_rgb(c))).max(axis=2) <= tolerance).sum()) for c in colours}


def check(colours: dict[str, dict[str, str]], charts_png: bytes, strokes: list[str], headers: list[str]) -> list[str]:
    """What the user would see wrong (empty: nothing): variants sharing a colour, a run colour not drawn
    (neither as a plotly line nor in the picture's pixels), a table column missing."""
    problems = []
    by_colour: dict[str, set[str]] = {}
    for v, runs in colours.items():
        for name, c in runs.items():
            if not c:
                problems.append(f"run {name} has no mlflow.runColor")
            by_colour.setdefault(c.lower(), set()).add(v)
    problems += [f"variants {sorted(vs)} share the colour {c}" for c, vs in by_colour.items() if len(vs) > 1]
    drawn = {_rgb(s) for s in strokes}
    every = sorted({c for runs in colours.values() for c in runs.values() if c})
    problems += [f"no chart line has the run colour {c}" for c in every if _rgb(c) not in drawn]
    counts = pixels_of(charts_png, every)
    problems += [f"the run colour {c} covers {n} pixels of the charts (< {MIN_PIXELS})"
                 for c, n in counts.items() if n < MIN_PIXELS]
    problems += [f"the runs table has no {col!r} column" for col in COLUMNS
                 if not any(col in h for h in headers)]
    print("variant colours: " + "; ".join(f"{v}: {sorted(set(r.values()))}" for v, r in sorted(colours.items())))
    print("pixels per run colour in the charts: " + ", ".join(f"{c} {n}" for c, n in counts.items()))
    return problems


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ui", default="http://127.0.0.1:5123")
    ap.add_argument("--experiment", default="1")
    ap.add_argument("--out", default="docs/img")
    ap.add_argument("--wait", type=float, default=120.0, help="seconds a page may take to be drawn")
    ap.add_argument("--check-only", action="store_true", help="check the colours and columns, write no picture")
    ns = ap.parse_args()
    from evo_ued.tracking.uiview import CURVES, LEVELS_VIEW_ID, VIEW_ID

    # The charts page must show the saved view's first row of curves drawn (the rest may be below the
    # fold); the levels page the fittest levels of at least two runs.
    chart = "&compareRunsMode=CHART"
    shots = {"ui-runs-accel-dr.png": (VIEW_ID, "&compareRunsMode=TABLE", 0, 0),
             "ui-charts-accel-dr.png": (VIEW_ID, chart, min(3, len(CURVES)), 0),
             "ui-levels-accel-dr.png": (LEVELS_VIEW_ID, chart, 0, 2)}
    seen: dict = {}
    pngs = shoot(ns.ui, ns.experiment, shots, wait=ns.wait, seen=seen)
    problems = check(run_colours(ns.ui, ns.experiment), pngs["ui-charts-accel-dr.png"],
                     seen[("ui-charts-accel-dr.png", "strokes")], seen[("ui-runs-accel-dr.png", "headers")])
    if not ns.check_only:
        for name, png in pngs.items():
            Path(ns.out, name).write_bytes(png)
            print(Path(ns.out, name))
    if problems:
        print("FAILED: " + "; ".join(problems))
        raise SystemExit(1)
    print("colour and column checks passed")


if __name__ == "__main__":
    main()
