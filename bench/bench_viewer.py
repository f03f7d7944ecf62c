"""Benchmark: the viewer's frames per second *displayed in a real browser* (headless
Chromium through Selenium, against ``mirrorenv view teapot`` on 127.0.0.1) while the
camera moves, for ``raster``, ``envmapping`` and ``mirror``, and the input-to-photon
latency of ``envmapping``; each next to the in-process rate of the same renderer core
measured in the same run (the baseline: rendering and tone mapping only, no encoding,
no transport, no browser).

Motion: the page itself sends an orbit message every 16 ms (a 60 Hz drag), so the
figures include the page's JavaScript, the WebSocket, the server's merging of the
inputs (the latest camera wins), JPEG encoding and the browser's decoding and drawing.
Frames/s counts frames drawn on the canvas. Latency: from sending one orbit message
(camera still) to drawing the first frame that shows it (the frame's ``input`` echo),
median of repeats. Targets (issue 21): 30, 30 and 10 frames/s; 100 ms.

    .venv/bin/python bench/bench_viewer.py [--quick]
"""

from __future__ import annotations

import re
import shutil
import signal
import statistics
import subprocess
import sys
import time

from common import REPO, SMOKE, report

QUICK = "--quick" in sys.argv
W, H = (64, 48) if QUICK else (320, 240)
SECONDS = 0.3 if SMOKE else 1.0 if QUICK else 5.0
LATENCY_REPEATS = 1 if SMOKE else 3 if QUICK else 15
RENDERERS = [("raster-fragment", ">= 30 frames/s"), ("envmapping-fragment", ">= 30 frames/s"),
             ("mirror", ">= 10 frames/s")]
if SMOKE:                     # the smoke run: the two GL renderers through the whole loop
    RENDERERS = RENDERERS[:2]  # (each switch must change the page's renderer)


class InProcess:
    """The baseline: ``ViewerCore.step`` in this process with the camera moving each
    frame (warm), measured right before and right after each browser measurement of
    the same renderer (the shared machine's load drifts within a run)."""

    def __init__(self):
        from mirrorenv.viewer.core import ViewerCore
        self.core = ViewerCore("teapot", width=W, height=H)

    def rate(self, name: str) -> float:
        core = self.core
        core.update(renderer=name)
        for _ in range(5):                            # load, trace the kernels, warm
            core.orbit(1.0, 0.0)
            core.step()
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < SECONDS or n < 3:
            core.orbit(0.5, 0.0)
            core.step()
            n += 1
        return n / (time.perf_counter() - t0)

    def close(self):
        self.core.close()


DRAG_JS = """
const [seconds, done] = [arguments[0], arguments[arguments.length - 1]];
const s = window.mirrorenvViewer;
const t0 = performance.now(), frames0 = s.frames, views0 = s.views || 0;
s.renderMs = [];
const timer = setInterval(() => s.send({type: "orbit", dx: 0.5, dy: 0}), 16);
setTimeout(() => {
  clearInterval(timer);
  const t1 = performance.now();
  done({fps: (s.frames - frames0) * 1000 / (t1 - t0), views: ((s.views || 0) - views0) * 1000 / (t1 - t0),
        latency: s.latency.slice(), render_ms: s.renderMs.slice()});
}, seconds * 1000);
"""

LATENCY_JS = """
const done = arguments[arguments.length - 1];
const s = window.mirrorenvViewer;
const t0 = performance.now();
const seq = s.send({type: "orbit", dx: 2, dy: 0});
function poll() {
  if (s.last && s.last.input >= seq && s.drawn >= t0) done(s.drawn - t0);
  else if (performance.now() - t0 > 20000) done(-1);
  else requestAnimationFrame(poll);
}
poll();
"""


def wait_final(d, after=-1, timeout=120):
    """Wait for a final frame of a view newer than version ``after``; its version."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        st = d.execute_script("const s = window.mirrorenvViewer; return s && s.last && [s.last.final, s.last.version];")
        if st and st[0] and st[1] > after:
            return st[1]
        time.sleep(0.05)
    raise SystemExit("benchmark: the view never became final")


def browser_rates(baseline: InProcess):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    p = subprocess.Popen([sys.executable, "-m", "mirrorenv", "view", "teapot", "--port", "0",
                          "--width", str(W), "--height", str(H), "--max-spp", "4"],
                         cwd=REPO, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    line = p.stdout.readline()
    m = re.search(r"http://127\.0\.0\.1:\d+/", line)
    if not m:
        p.kill()
        raise SystemExit(f"benchmark: the viewer did not start: {line} {p.stderr.read()}")
    o = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        o.add_argument(a)
    d = webdriver.Chrome(options=o, service=Service(shutil.which("chromedriver")))
    d.set_script_timeout(60)
    out = {}
    try:
        d.get(m.group(0))
        wait_final(d)
        for name, _ in RENDERERS:
            before = baseline.rate(name)
            v = wait_final(d)
            d.execute_script(f"window.mirrorenvViewer.send({{type: 'set', settings: {{renderer: '{name}'}}}});")
            wait_final(d, after=v)
            d.execute_async_script(DRAG_JS, 0.5)           # warm: kernels of moving views
            res = d.execute_async_script(DRAG_JS, SECONDS)
            out[name] = {"fps": res["fps"], "views": res["views"],
                         "in_process": 0.5 * (before + baseline.rate(name)),
                         "render_ms": statistics.median(res["render_ms"]) if res["render_ms"] else float("nan"),
                         "moving_latency": statistics.mean(res["latency"]) if res["latency"] else float("nan")}
            if name.startswith("envmapping"):
                lat = []
                for _ in range(LATENCY_REPEATS):
                    wait_final(d)
                    time.sleep(0.1)
                    lat.append(d.execute_async_script(LATENCY_JS))
                out[name]["latency"] = statistics.median(lat)
                out[name]["latency_max"] = max(lat)
    finally:
        d.quit()
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=30)
    return out


def main():
    print(f"teapot at {W}x{H}, camera moving; each renderer in-process, in the browser, "
          f"in-process again (same run, interleaved)")
    baseline = InProcess()
    try:
        if not (shutil.which("chromium") and shutil.which("chromedriver")):
            print("no chromium/chromedriver (setup.sh installs them): in-process rates only")
            rates = {name: baseline.rate(name) for name, _ in RENDERERS}
            for name, _ in RENDERERS:
                report(f"{name} in-process frames/s vs raster-fragment", rates[name],
                       rates["raster-fragment"], "frames/s")
            return
        shown = browser_rates(baseline)
    finally:
        baseline.close()
    for name, target in RENDERERS:
        # New views drawn per second (frames of a camera state not shown before); the
        # count of all frames drawn also has mirror's refining passes between inputs.
        report(f"{name}: new views/s displayed in the browser vs in-process", shown[name]["views"],
               shown[name]["in_process"], "frames/s", target)
        # The server's own render time of the frames drawn bounds the views/s (a check
        # on the count: views/s above 1000 / render_ms would be a counting error).
        print(f"{name}: all frames drawn {shown[name]['fps']:.1f}/s; server render time of "
              f"the frames drawn {shown[name]['render_ms']:.1f} ms median")
    em = shown["envmapping-fragment"]
    report("envmapping-fragment: input-to-photon latency (median, camera still) vs one "
           "in-process frame", em["latency"], 1e3 / em["in_process"], "ms", "<= 100 ms")
    print(f"envmapping-fragment: latency max {em['latency_max']:.0f} ms; while dragging at 60 Hz "
          f"{em['moving_latency']:.0f} ms mean")
    for name, _ in RENDERERS:
        print(f"{name}: latency while dragging {shown[name]['moving_latency']:.0f} ms mean")
    print(f"load average while measuring: {open('/proc/loadavg').read().split()[0]} "
          f"(on {__import__('os').cpu_count()} cores)")


if __name__ == "__main__":
    main()
