#!/usr/bin/env python3
"""Opens an sdt report in headless Chromium and checks it as a reader's browser shows it.

    check_report.py --chromium PATH --page DIR/index.html --screenshot OUT.png [--tiles H]

Drives Chromium over the DevTools protocol on a pipe (--remote-debugging-pipe: no port, no
network, no client library; Python's standard library only). It loads the page from file://,
waits for it, and checks that every <img> loaded with a size, that no console message, exception
or failed load was an error, and that the page has its sections. It writes a full-page
screenshot (and, with --tiles H, the page cut in tiles H pixels tall, for looking at), then prints
one JSON object with what it found and exits 0 when everything passed, 1 when something failed,
2 when Chromium could not be driven.
"""

import argparse
import base64
import fcntl
import json
import os
import select
import subprocess
import sys
import tempfile
import time

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-default-apps",
    "--mute-audio",
    "--hide-scrollbars",
    "--remote-debugging-pipe",
]

PROBE = """(() => {
  const imgs = [...document.images];
  return {
    title: document.title,
    images: imgs.length,
    broken: imgs.filter(i => !(i.complete && i.naturalWidth > 0 && i.naturalHeight > 0))
                .map(i => i.getAttribute('src')),
    sections: [...document.querySelectorAll('main > section')].map(s => s.id),
    width: document.documentElement.scrollWidth,
    height: document.documentElement.scrollHeight,
    overflowing: [...document.querySelectorAll('main img')]
        .filter(i => i.getBoundingClientRect().right > document.documentElement.clientWidth + 1)
        .map(i => i.getAttribute('src')),
  };
})()"""


class Browser:
    """A Chromium child and the two pipe ends of its DevTools connection."""

    def __init__(self, chromium, profile):
        to_child_r, self.to_child = os.pipe()
        self.from_child, from_child_w = os.pipe()

        def fds():
            # The child reads commands on fd 3 and writes replies on fd 4.
            a = fcntl.fcntl(to_child_r, fcntl.F_DUPFD, 10)
            b = fcntl.fcntl(from_child_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [chromium, *FLAGS, f"--user-data-dir={profile}", "about:blank"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            preexec_fn=fds,
            close_fds=False,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self.buf = b""
        self.next_id = 0
        self.events = []

    def send(self, method, params=None, session=None):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.to_child, json.dumps(msg).encode() + b"\0")
        return self.next_id

    def read(self, deadline):
        """The next message, or None at the deadline."""
        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self.from_child], [], [], left)
            if not ready:
                return None
            chunk = os.read(self.from_child, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self.buf += chunk
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method, params=None, session=None, timeout=30):
        want = self.send(method, params, session)
        deadline = time.monotonic() + timeout
        while True:
            msg = self.read(deadline)
            if msg is None:
                raise RuntimeError(f"no answer to {method} within {timeout} s")
            if msg.get("id") == want:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)

    def wait_event(self, name, timeout=30):
        for e in self.events:
            if e["method"] == name:
                return e
        deadline = time.monotonic() + timeout
        while True:
            msg = self.read(deadline)
            if msg is None:
                raise RuntimeError(f"no {name} within {timeout} s")
            if "method" in msg:
                self.events.append(msg)
                if msg["method"] == name:
                    return msg

    def close(self):
        try:
            self.send("Browser.close")
            self.proc.wait(timeout=10)
        except Exception:
            self.proc.kill()
            self.proc.wait()


def errors_of(events):
    """Console errors, exceptions and failed loads, as text."""
    out = []
    for e in events:
        m, p = e["method"], e.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append("console: " + " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
        elif m == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            out.append("exception: " + d.get("text", "") + " " + str(d.get("exception", {}).get("description", "")))
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            entry = p["entry"]
            out.append(f"log: {entry.get('text', '')} {entry.get('url', '')}".strip())
        elif m == "Network.loadingFailed":
            out.append(f"load failed: {p.get('errorText', '')} ({p.get('type', '')})")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chromium", required=True)
    ap.add_argument("--page", required=True)
    ap.add_argument("--screenshot", required=True)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--tiles", type=int, default=0, help="also write tiles this many pixels tall")
    ap.add_argument("--timeout", type=float, default=90)
    args = ap.parse_args()
    url = "file://" + os.path.abspath(args.page)

    with tempfile.TemporaryDirectory(prefix="sdt-chromium-") as profile:
        b = Browser(args.chromium, profile)
        try:
            target = b.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            s = b.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                b.call(f"{domain}.enable", session=s)
            b.call("Emulation.setDeviceMetricsOverride",
                   {"width": args.width, "height": 900, "deviceScaleFactor": 1, "mobile": False}, session=s)
            b.events.clear()
            nav = b.call("Page.navigate", {"url": url}, session=s)
            if nav.get("errorText"):
                raise RuntimeError(f"navigating to {url}: {nav['errorText']}")
            b.wait_event("Page.loadEventFired", timeout=args.timeout)
            probe = b.call("Runtime.evaluate", {"expression": PROBE, "returnByValue": True}, session=s)
            found = probe["result"]["value"]
            height = min(int(found["height"]), 30000)
            b.call("Emulation.setDeviceMetricsOverride",
                   {"width": args.width, "height": height, "deviceScaleFactor": 1, "mobile": False}, session=s)
            shot = b.call("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True},
                          session=s, timeout=args.timeout)
            os.makedirs(os.path.dirname(os.path.abspath(args.screenshot)), exist_ok=True)
            with open(args.screenshot, "wb") as f:
                f.write(base64.b64decode(shot["data"]))
            tiles = []
            if args.tiles > 0:
                stem, ext = os.path.splitext(args.screenshot)
                for k, y in enumerate(range(0, height, args.tiles)):
                    clip = {"x": 0, "y": y, "width": args.width, "height": min(args.tiles, height - y), "scale": 1}
                    t = b.call("Page.captureScreenshot", {"format": "png", "clip": clip, "captureBeyondViewport": True}, session=s)
                    path = f"{stem}-{k + 1}{ext}"
                    with open(path, "wb") as f:
                        f.write(base64.b64decode(t["data"]))
                    tiles.append(path)
            # Late events (a failed load after the load event, an error in a late callback).
            try:
                while (msg := b.read(time.monotonic() + 0.5)) is not None:
                    if "method" in msg:
                        b.events.append(msg)
            except RuntimeError:
                pass
        except Exception as e:  # noqa: BLE001 - anything here means Chromium could not be driven
            err = b.proc.stderr.read1(4000).decode(errors="replace") if b.proc.poll() is not None else ""
            b.close()
            print(json.dumps({"ok": False, "driver_error": str(e), "chromium_stderr": err}))
            return 2
        b.close()

    errors = errors_of(b.events)
    found.update({
        "url": url,
        "screenshot": args.screenshot,
        "tiles": tiles,
        "errors": errors,
    })
    found["ok"] = not found["broken"] and not errors and found["images"] > 0 and bool(found["sections"])
    print(json.dumps(found, indent=1))
    return 0 if found["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
