#!/usr/bin/env python3
"""Screenshots of a recording as the Rerun web viewer shows it, in headless
Chromium (no display, no GPU: SwiftShader's software WebGL).

    viewer-screenshot.py RECORDING.rrd OUT.png [--wait-s 15] [--every-s 5]
                         [--max-s 240] [--stop-file PATH] [--size 1600x1000]

Serves the recording with `rerun --web-viewer` (the `rerun` next to this
Python, i.e. the venv of scripts/install-test-deps.sh), opens it in
`chromium --headless`, and takes screenshots over the DevTools protocol:
the first after --wait-s, then one every --every-s, each written whole (a
rename) to OUT-001.png, OUT-002.png, … The wasm viewer compiles and renders
in real time, so how long that takes depends on the machine's load: a
caller that knows what a rendered page looks like creates --stop-file once
a shot shows it, and the script stops before its next shot; without a stop
file it stops after --max-s. Everything it starts is stopped on the way
out; every wait is bounded.
"""

import argparse
import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request

import websocket  # websocket-client


def free_port():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def wait_for(url, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                return response.read()
        except OSError:
            if time.monotonic() > deadline:
                sys.exit(f"viewer-screenshot: {what} did not answer at {url} within {timeout_s} s")
            time.sleep(0.2)


def stop(process):
    """Stops the process and everything it started: each runs in its own
    session (the venv's `rerun` is a Python wrapper around the real viewer,
    and Chromium forks renderers), so the whole group goes."""
    for sig, wait_s in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            return
        try:
            process.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue
        # The leader is gone; make sure no member of its group outlives it.
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        return


def capture(connection, request_id, path):
    """One screenshot over DevTools, written to `path` whole (a rename)."""
    connection.send(json.dumps({"id": request_id, "method": "Page.captureScreenshot",
                                "params": {"format": "png"}}))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        message = json.loads(connection.recv())
        if message.get("id") == request_id:
            if "result" not in message:
                sys.exit(f"viewer-screenshot: screenshot failed: {message}")
            partial = path + ".part"
            with open(partial, "wb") as out:
                out.write(base64.b64decode(message["result"]["data"]))
            os.replace(partial, path)
            return
    sys.exit("viewer-screenshot: no screenshot within 60 s")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording")
    parser.add_argument("png")
    parser.add_argument("--wait-s", type=float, default=15.0,
                        help="time for the viewer to load and render before the first shot")
    parser.add_argument("--every-s", type=float, default=5.0, help="time between shots")
    parser.add_argument("--max-s", type=float, default=240.0,
                        help="no shot later than this after the page opened")
    parser.add_argument("--stop-file", help="stop once this file exists")
    parser.add_argument("--size", default="1600x1000", help="window size WIDTHxHEIGHT")
    args = parser.parse_args()
    width, height = (int(value) for value in args.size.split("x"))

    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    chromium = shutil.which("chromium")
    if not os.path.exists(rerun):
        sys.exit(f"viewer-screenshot: {rerun} not found (pip install rerun-sdk==0.36.3)")
    if chromium is None:
        sys.exit("viewer-screenshot: chromium not found (apt-get install chromium)")

    grpc_port, web_port, devtools_port = free_port(), free_port(), free_port()
    scratch = tempfile.mkdtemp(prefix="viewer-screenshot-")
    log = open(os.path.join(scratch, "viewer.log"), "w")
    processes = []
    try:
        viewer = subprocess.Popen(
            [rerun, "--web-viewer", "--bind", "127.0.0.1",
             "--port", str(grpc_port), "--web-viewer-port", str(web_port), args.recording],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
            # --web-viewer also tries to open a browser; there is none.
            env={**os.environ, "BROWSER": "true"})
        processes.append(viewer)
        wait_for(f"http://127.0.0.1:{web_port}/", 60, "the Rerun web viewer")
        url = (f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}"
               f"%2Fproxy&renderer=webgl")
        browser = subprocess.Popen(
            [chromium, "--headless", "--no-sandbox", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
             "--disable-background-networking", "--disable-component-update",
             "--disable-sync", "--no-first-run", "--disable-quic",
             "--hide-scrollbars", "--remote-allow-origins=*",
             f"--user-data-dir={os.path.join(scratch, 'profile')}",
             f"--remote-debugging-port={devtools_port}",
             f"--window-size={width},{height}", url],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        processes.append(browser)
        targets = json.loads(wait_for(f"http://127.0.0.1:{devtools_port}/json/list", 60,
                                      "Chromium's DevTools"))
        pages = [target for target in targets if target.get("type") == "page"]
        if not pages:
            sys.exit(f"viewer-screenshot: no page in Chromium: {targets}")
        connection = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=60)
        opened = time.monotonic()
        stem = args.png[:-4] if args.png.endswith(".png") else args.png
        shot = 0
        next_shot = opened + args.wait_s
        while next_shot <= opened + args.max_s:
            time.sleep(max(0.0, next_shot - time.monotonic()))
            if args.stop_file and os.path.exists(args.stop_file):
                print(f"viewer-screenshot: stopped after {shot} shots")
                return
            for process, name in ((viewer, "rerun"), (browser, "chromium")):
                if process.poll() is not None:
                    sys.exit(f"viewer-screenshot: {name} exited early ({process.returncode}); "
                             f"log in {log.name}")
            shot += 1
            path = f"{stem}-{shot:03}.png"
            capture(connection, shot, path)
            print(f"viewer-screenshot: wrote {path} ({width}x{height}) "
                  f"{time.monotonic() - opened:.0f} s after the page opened", flush=True)
            next_shot += args.every_s
        print(f"viewer-screenshot: {shot} shots in {args.max_s:.0f} s, no stop file")
    finally:
        for process in reversed(processes):
            stop(process)
        log.close()
        shutil.rmtree(os.path.join(scratch, "profile"), ignore_errors=True)


if __name__ == "__main__":
    main()
