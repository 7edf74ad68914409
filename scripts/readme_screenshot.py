"""Takes the README's screenshot of the Rerun web viewer showing a real run.

Usage (after scripts/bootstrap.sh --rerun and `pip install websocket-client` into that venv):
  .deps/rerun-venv/bin/python scripts/readme_screenshot.py RUN_DIR/run.rrd docs/rerun-web-viewer.png

Serves the recording with `rerun --serve-web` on 127.0.0.1, opens the web viewer in headless
Chromium (software WebGL) over the DevTools protocol, waits for it to render, and saves a PNG.
"""
import base64
import json
import os
import signal
import tempfile
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import websocket

rrd, out = Path(sys.argv[1]), Path(sys.argv[2])
wait = float(sys.argv[3]) if len(sys.argv) > 3 else 45.0
rerun = Path(sys.executable).parent / "rerun"
viewer = subprocess.Popen(
    [str(rerun), str(rrd), "--serve-web", "--bind", "127.0.0.1", "--port", "9876", "--web-viewer-port", "9090"],
    stdout=subprocess.DEVNULL,
    stderr=subprocess.DEVNULL,
    start_new_session=True,  # the pip `rerun` is a wrapper: kill its whole group at the end
)
profile = tempfile.mkdtemp()  # a fresh profile: no blueprint cached from an earlier recording
chrome = subprocess.Popen(
    [
        "chromium", "--headless=new", "--no-sandbox", "--disable-gpu-sandbox", "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader", "--remote-debugging-port=9222", "--remote-debugging-address=127.0.0.1",
        "--window-size=1600,900", f"--user-data-dir={profile}", "--remote-allow-origins=http://127.0.0.1:9222", "about:blank",
    ],
    stdout=subprocess.DEVNULL,
    stderr=subprocess.DEVNULL,
    start_new_session=True,
)
try:
    for _ in range(60):
        try:
            targets = json.load(urllib.request.urlopen("http://127.0.0.1:9222/json"))
            page = next(t for t in targets if t["type"] == "page")
            break
        except Exception:
            time.sleep(0.5)
    ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=120, suppress_origin=True)
    ids = iter(range(1, 10**6))

    def call(method, **params):
        i = next(ids)
        ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            msg = json.loads(ws.recv())
            if msg.get("id") == i:
                return msg.get("result", {})

    call("Emulation.setDeviceMetricsOverride", width=1600, height=900, deviceScaleFactor=1, mobile=False)
    url = "http://127.0.0.1:9090/?url=" + urllib.request.quote("rerun+http://127.0.0.1:9876/proxy", safe="")
    call("Page.navigate", url=url)
    time.sleep(wait)
    shot = call("Page.captureScreenshot", format="png")
    out.write_bytes(base64.b64decode(shot["data"]))
    print(f"wrote {out}")
finally:
    for p in (chrome, viewer):
        os.killpg(p.pid, signal.SIGTERM)
