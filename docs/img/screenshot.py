"""Screenshot of rerun's web viewer in headless Chromium (how docs/img/rerun-aperture.png
was made).

    flightctl sim --scenario aperture --controller st-mpc --rerun save /tmp/a.rrd
    rerun --serve-web --web-viewer-port 9090 --port 9877 /tmp/a.rrd &
    python docs/img/screenshot.py docs/img/rerun-aperture.png --at 0.15

Needs `chromium` (Debian package) and `websocket-client` (PyPI); drives Chromium over the
DevTools protocol: loads the viewer, waits for it (software WebGL, SwiftShader), clicks
the time line at fraction --at of its length, captures the page.
"""

import argparse
import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request

import websocket

ap = argparse.ArgumentParser()
ap.add_argument("out")
ap.add_argument("--url", default="http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1"
                                 "%3A9877%2Fproxy")
ap.add_argument("--wait", type=float, default=25.0, help="s for the viewer to load")
ap.add_argument("--at", type=float, default=None, help="timeline fraction to click")
ap.add_argument("--size", default="1800x1000")
args = ap.parse_args()
w, h = (int(v) for v in args.size.split("x"))
profile = tempfile.mkdtemp(prefix="chromium-")
chrome = subprocess.Popen(
    ["chromium", "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
     "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", f"--window-size={w},{h}",
     "--hide-scrollbars", "--remote-debugging-port=9333", f"--user-data-dir={profile}",
     "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
try:
    for _ in range(100):
        try:
            tabs = json.load(urllib.request.urlopen("http://127.0.0.1:9333/json"))
            break
        except OSError:
            time.sleep(0.2)
    tab = next(t for t in tabs if t["type"] == "page")
    ws = websocket.create_connection(tab["webSocketDebuggerUrl"], timeout=60)
    ids = iter(range(1, 10**6))

    def call(method, **params):
        i = next(ids)
        ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            m = json.loads(ws.recv())
            if m.get("id") == i:
                return m

    call("Emulation.setDeviceMetricsOverride", width=w, height=h, deviceScaleFactor=1,
         mobile=False)
    call("Page.navigate", url=args.url)
    time.sleep(args.wait)
    if args.at is not None:           # the time line runs from x = 0.147 w to 0.882 w
        x, y = w * (0.147 + args.at * (0.882 - 0.147)), h * 0.985
        for kind in ("mousePressed", "mouseReleased"):
            call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left",
                 clickCount=1)
        time.sleep(4.0)
    shot = call("Page.captureScreenshot", format="png")
    with open(args.out, "wb") as fh:
        fh.write(base64.b64decode(shot["result"]["data"]))
    print("wrote", args.out)
finally:
    chrome.terminate()
    chrome.wait()
    shutil.rmtree(profile, ignore_errors=True)
