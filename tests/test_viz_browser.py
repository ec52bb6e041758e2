"""The web viewer, in headless Chromium, loads a recorded .rrd and holds the tube entities.

A page of ours runs rerun's own web viewer (re_viewer.js and its wasm, as served by the
web-viewer server `--rerun serve-web` starts), opens the recording by URL, and once the
viewer has ingested it, posts back what the viewer holds (`WebHandle.save_recording()`):
the entity paths are read from those bytes, so they are what the browser side loaded, not
what the SDK wrote. Skipped where no Chromium is installed (Debian: apt install chromium).
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import tempfile
import threading
import time
import urllib.request
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from flightctl.cli import main  # noqa: E402
from flightctl.viz.logger import start_web_viewer  # noqa: E402

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") \
    or shutil.which("google-chrome")

PAGE = """<!doctype html><html><body>
<canvas id="c" width="900" height="600"></canvas>
<script src="re_viewer.js"></script>
<script>
async function report(path, body) { await fetch(path, {method: "POST", body: body}); }
(async () => {
  let last = "";
  try {
    await wasm_bindgen("re_viewer_bg.wasm");
    const handle = new wasm_bindgen.WebHandle({url: [location.origin + "/rec.rrd"],
      hideWelcomeScreen: true, enableHistory: false, persist: false, notebook: false});
    await handle.start(document.getElementById("c"));
    let size = -1;                  // ingested in the background: post each new state
    for (let i = 0; i < 200; i++) {
      await new Promise(r => setTimeout(r, 1000));
      try {
        const bytes = handle.save_recording();
        if (bytes.length !== size) { size = bytes.length; await report("/saved", bytes); }
      } catch (e) { last = String(e); }
    }
    await report("/error", "still loading after 200 s: " + last);
  } catch (e) { await report("/error", String(e)); }
})();
</script></body></html>"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium installed (apt install chromium)")
def test_web_viewer_loads_a_recording_with_its_tubes(tmp_path):
    rrd = tmp_path / "rec.rrd"
    assert main(["sim", "--scenario", "aperture", "--controller", "st-mpc", "--rerun",
                 "save", str(rrd)]) in (0, 1)
    web_port, grpc_port = _free_port(), _free_port()
    viewer = start_web_viewer(web_port, "127.0.0.1", grpc_port)
    try:
        assets = {name: urllib.request.urlopen(f"http://127.0.0.1:{web_port}/{name}",
                                               timeout=60).read()
                  for name in ("re_viewer.js", "re_viewer_bg.wasm")}
    finally:
        viewer.terminate()
        viewer.wait(timeout=10)
    files = {"/test.html": (PAGE.encode(), "text/html"),
             "/re_viewer.js": (assets["re_viewer.js"], "text/javascript"),
             "/re_viewer_bg.wasm": (assets["re_viewer_bg.wasm"], "application/wasm"),
             "/rec.rrd": (rrd.read_bytes(), "application/octet-stream")}
    posted: dict[str, bytes] = {}
    lock = threading.Lock()
    fresh = threading.Event()
    required = ("/world/tube", "/world/prediction", "/world/drone", "/plots/tube_radius")

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802
            body, kind = files.get(self.path, (b"", "text/plain"))
            self.send_response(200 if self.path in files else 404)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_POST(self):  # noqa: N802
            body = self.rfile.read(int(self.headers["Content-Length"]))
            with lock:
                posted[self.path] = body
            self.send_response(200)
            self.send_header("Content-Length", "0")
            self.end_headers()
            fresh.set()

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    profile = tempfile.mkdtemp(prefix="chromium-", dir=tmp_path)
    chrome = subprocess.Popen(
        [CHROMIUM, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-quic", f"--user-data-dir={profile}",
         f"http://127.0.0.1:{server.server_address[1]}/test.html"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    paths: set[str] = set()
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and chrome.poll() is None:
            if not fresh.wait(1.0):
                continue
            fresh.clear()
            with lock:
                error, saved = posted.get("/error"), posted.get("/saved")
            if error is not None:
                break
            if saved:
                held = tmp_path / "held_by_viewer.rrd"
                held.write_bytes(saved)
                paths = {str(c.entity_path) for c in RrdReader(str(held)).stream()}
                if all(p in paths for p in required):
                    break
    finally:
        chrome.terminate()
        try:
            chrome.wait(timeout=20)
        except subprocess.TimeoutExpired:
            chrome.kill()
        server.shutdown()
    assert "/error" not in posted, posted["/error"].decode(errors="replace")
    assert "/saved" in posted, "the page never reported (Chromium ended or timed out)"
    for path in required:
        assert path in paths, sorted(paths)
