#!/usr/bin/env python3
"""Browser test of the web viewer: serves target/web with `hpano serve`, loads the page in headless
Chromium (Debian's chromium + chromium-driver, driven over WebDriver with the standard library only), waits
until the sample walk's first frame is drawn, takes a screenshot and checks it is not blank and that the
panorama panel shows an image (many colours, real contrast), drops a file on the page and waits until the
viewer shows it, then prints the bundle size and the time from page load to the first frame.

Usage: scripts/web_test.py HPANO_BINARY [--save docs/web_screenshot.png] [--json OUT.json]
Run by scripts/test after scripts/web; exits non-zero on any failure.
"""

import argparse
import base64
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
import zlib

WEB_DIR = "target/web"
WIDTH, HEIGHT = 1600, 1000
TIMEOUT_S = 180


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port, timeout_s, what):
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.1)
    raise SystemExit(f"web_test: {what} did not listen on port {port} within {timeout_s} s")


class WebDriver:
    def __init__(self, port):
        self.base = f"http://127.0.0.1:{port}"
        self.session = None

    def call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.base + path, data=data, method=method,
                                         headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(request, timeout=120) as response:
                return json.loads(response.read())["value"]
        except urllib.error.HTTPError as err:
            raise SystemExit(f"web_test: WebDriver {method} {path}: {err.read().decode(errors='replace')}")

    def start(self, profile_dir):
        args = [
            "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", f"--user-data-dir={profile_dir}", f"--window-size={WIDTH},{HEIGHT}",
            # WebGL2 on the CPU (SwiftShader): the machine has no GPU.
            "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
        ]
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": "/usr/bin/chromium", "args": args},
        }}}
        self.session = self.call("POST", "/session", caps)["sessionId"]

    def script(self, source):
        return self.call("POST", f"/session/{self.session}/execute/sync", {"script": source, "args": []})

    def quit(self):
        if self.session:
            try:
                self.call("DELETE", f"/session/{self.session}")
            except SystemExit:
                pass


def decode_png(data):
    """8-bit RGB/RGBA, non-interlaced PNG (what Chromium writes) to (width, height, channels, rows)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    pos, idat, width = 8, b"", None
    while pos < len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            width, height = int.from_bytes(body[0:4], "big"), int.from_bytes(body[4:8], "big")
            depth, colour, interlace = body[8], body[9], body[12]
            assert depth == 8 and colour in (2, 6) and interlace == 0, f"PNG kind {depth}/{colour}/{interlace}"
            channels = 3 if colour == 2 else 4
        elif kind == b"IDAT":
            idat += body
    raw = zlib.decompress(idat)
    stride = width * channels
    rows, previous = [], bytearray(stride)
    for y in range(height):
        kind = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for x in range(stride):
            a = line[x - channels] if x >= channels else 0
            b = previous[x]
            c = previous[x - channels] if x >= channels else 0
            if kind == 1:
                line[x] = (line[x] + a) & 255
            elif kind == 2:
                line[x] = (line[x] + b) & 255
            elif kind == 3:
                line[x] = (line[x] + (a + b) // 2) & 255
            elif kind == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line))
        previous = line
    return width, height, channels, rows


def region_stats(png, x0, y0, w, h, step=2):
    """Distinct colours (quantised to 5 bits) and the luminance standard deviation of a region."""
    width, height, channels, rows = png
    colours, lum = set(), []
    for y in range(max(0, y0), min(height, y0 + h), step):
        row = rows[y]
        for x in range(max(0, x0), min(width, x0 + w), step):
            r, g, b = row[x * channels], row[x * channels + 1], row[x * channels + 2]
            colours.add((r >> 3, g >> 3, b >> 3))
            lum.append(0.299 * r + 0.587 * g + 0.114 * b)
    mean = sum(lum) / max(1, len(lum))
    std = (sum((v - mean) ** 2 for v in lum) / max(1, len(lum))) ** 0.5
    return len(colours), std


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("hpano")
    parser.add_argument("--save", help="write the screenshot here")
    parser.add_argument("--json", help="write the measurements here")
    args = parser.parse_args()
    for name in ("index.html", "hpano.js", "hpano_bg.wasm", "walk_clean.mcap"):
        if not os.path.isfile(os.path.join(WEB_DIR, name)):
            raise SystemExit(f"web_test: {WEB_DIR}/{name} is missing: run bash scripts/web first")

    web_port, driver_port = free_port(), free_port()
    server = subprocess.Popen([args.hpano, "serve", "--port", str(web_port), "--dir", WEB_DIR],
                              stdout=subprocess.DEVNULL)
    chromedriver = subprocess.Popen(["/usr/bin/chromedriver", f"--port={driver_port}"],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    driver = WebDriver(driver_port)
    try:
        wait_for_port(web_port, 30, "hpano serve")
        wait_for_port(driver_port, 30, "chromedriver")
        with tempfile.TemporaryDirectory() as profile:
            driver.start(profile)
            driver.call("POST", f"/session/{driver.session}/url", {"url": f"http://127.0.0.1:{web_port}/"})
            deadline, state = time.time() + TIMEOUT_S, {}
            while time.time() < deadline:
                state = driver.script(
                    "const s = document.getElementById('status');"
                    "return {first: document.body.dataset.firstFrameMs || null,"
                    " rect: document.body.dataset.panoramaRect || null,"
                    " frame: document.body.dataset.frame || null,"
                    " status: s ? s.textContent : null,"
                    " dpr: window.devicePixelRatio};")
                if state["first"] and state["rect"]:
                    break
                time.sleep(0.25)
            else:
                raise SystemExit(f"web_test: no frame drawn within {TIMEOUT_S} s; page state {state}")
            # Let the scores and the plots fill in, then take the picture.
            time.sleep(3)
            state = driver.script("const d = document.body.dataset;"
                                  "return {rect: d.panoramaRect, dpr: window.devicePixelRatio, frame: d.frame,"
                                  " longest: d.longestTaskMs || null, longest_what: d.longestTask || null,"
                                  " fetched: d.fetchedMs || null};") | {"first": state["first"]}
            shot = base64.b64decode(driver.call("GET", f"/session/{driver.session}/screenshot"))
            # Drop a file on the page as a user would (a File in a DragEvent's DataTransfer, here the walk's
            # bytes under another name) and wait until the viewer shows its first frame.
            driver.script(
                "fetch('walk_clean.mcap').then(r => r.arrayBuffer()).then(buf => {"
                " const dt = new DataTransfer();"
                " dt.items.add(new File([buf], 'dropped_walk.mcap'));"
                " const canvas = document.getElementById('hpano_canvas');"
                " for (const kind of ['dragenter', 'dragover', 'drop'])"
                "  canvas.dispatchEvent(new DragEvent(kind, {dataTransfer: dt, bubbles: true, cancelable: true}));"
                "}); return true;")
            dropped_at, dropped = time.time(), None
            while time.time() < dropped_at + TIMEOUT_S:
                dropped = driver.script("return document.body.dataset.recording || null;")
                if dropped == "dropped_walk.mcap":
                    break
                time.sleep(0.1)
            else:
                raise SystemExit(f"web_test: the dropped file was not shown within {TIMEOUT_S} s ({dropped})")
            drop_s = time.time() - dropped_at
    finally:
        driver.quit()
        chromedriver.terminate()
        server.terminate()

    if args.save:
        tmp = args.save + ".tmp"
        with open(tmp, "wb") as f:
            f.write(shot)
        os.replace(tmp, args.save)
    png = decode_png(shot)
    width, height = png[0], png[1]
    dpr = float(state.get("dpr") or 1.0)
    x, y, w, h = (round(float(v) * dpr) for v in state["rect"].split(","))
    page_colours, page_std = region_stats(png, 0, 0, width, height, step=4)
    pano_colours, pano_std = region_stats(png, x, y, w, h)
    result = {
        "first_frame_ms": float(state["first"]),
        "drop_to_frame_s": round(drop_s, 2),
        "fetched_ms": float(state["fetched"]) if state.get("fetched") else None,
        "frame": int(state["frame"]),
        "longest_task_ms": float(state["longest"]) if state.get("longest") else None,
        "longest_task": state.get("longest_what"),
        "screenshot": [width, height],
        "panorama_rect_px": [x, y, w, h],
        "page_colours": page_colours, "page_luminance_std": round(page_std, 1),
        "panorama_colours": pano_colours, "panorama_luminance_std": round(pano_std, 1),
        "wasm_bytes": os.path.getsize(os.path.join(WEB_DIR, "hpano_bg.wasm")),
        "js_bytes": os.path.getsize(os.path.join(WEB_DIR, "hpano.js")),
    }
    print(json.dumps(result))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    failures = []
    if page_colours < 50 or page_std < 10:
        failures.append("the page looks blank")
    if w < 200 or h < 100:
        failures.append(f"the panorama panel is {w} x {h} px")
    # A rendered panorama with its LiDAR overlay has hundreds of colours; an empty panel or a flat texture
    # a handful.
    if pano_colours < 300 or pano_std < 15:
        failures.append("the panorama panel shows no image")
    if failures:
        raise SystemExit("web_test: " + "; ".join(failures) + f" ({result})")
    print(f"web_test: ok, first frame {result['first_frame_ms']:.0f} ms after navigation start")


if __name__ == "__main__":
    sys.exit(main())
