"""The dashboard's what-if latency, measured in headless chromium: from a parameter's input event
to the last plot drawn, with the 3D scene open, for values never run before.

``python -m benchmarks.whatif [--n 20] [--old 5] [--url http://127.0.0.1:8000]`` starts
``apu-servo serve`` on a free loopback port (unless ``--url`` names a running one), opens the page
in Debian's chromium (``/usr/bin/chromium``), waits for the scene, then

- the what-if path: moves d1's slider to ``--n`` new values, one at a time (each an ``input``
  event; the page asks ``POST /api/simulate?format=f32`` for the series it draws and replaces the
  plots' data); the page itself times each (``S.whatif.latencies``: the event's timestamp to the
  draw hook of the last plot, ``performance.now()``);
- the old path, in the same session for a ratio: types a new value in d1's field (a ``change``
  event: the 300 ms debounce, the JSON of every series, the plots rebuilt), timed the same way.

It prints the median and p90 of each and their ratio; nothing is asserted.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import time
from collections.abc import Iterator

from benchmarks.server_load import server, wait_ready

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]

WHATIF = """async (v) => {
  const s = document.querySelector('.pslider[data-slider="d1"]');
  const n = S.whatif.latencies.length;
  s.value = String(v);
  s.dispatchEvent(new Event("input", { bubbles: true }));
  for (let i = 0; i < 3000 && S.whatif.latencies.length <= n; i++) await new Promise((r) => setTimeout(r, 5));
  return S.whatif.latencies.length > n ? S.whatif.latencies[S.whatif.latencies.length - 1] : null;
}"""

OLD = """async (v) => {
  const el = document.querySelector("#p-d1");
  const n = S.runCount;
  let t1 = null;
  el.value = String(v);
  const ev = new Event("change", { bubbles: true });
  const t0 = ev.timeStamp;
  S.onDrawn = null;
  el.dispatchEvent(ev);
  for (let i = 0; i < 6000 && S.runCount <= n; i++) await new Promise((r) => setTimeout(r, 1));
  // the run is in: wait for the last plot of its (rebuilt) plots to draw
  await new Promise((r) => { S.onDrawn = (t) => { t1 = t; r(); }; setTimeout(r, 3000); });
  if (t1 === null && S.plots.every((p) => p.drawn === S.dataGen)) t1 = performance.now();
  return t1 === null ? null : t1 - t0;
}"""


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


@contextlib.contextmanager
def target(url: str | None) -> Iterator[str]:
    if url:
        yield url
        return
    import httpx

    with server() as (base, _t, proc), httpx.Client() as c:
        wait_ready(c, base, proc, timeout=180)
        yield base


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=20, help="what-if values (each never run before)")
    ap.add_argument("--old", type=int, default=5, help="values through the old path (typed, debounced)")
    ap.add_argument("--url", default=None, help="a running server instead of starting one")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    with target(args.url) as base, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.set_default_timeout(180_000)
        page.goto(base + "/")
        page.wait_for_function("S.runCount >= 1 && !S.busy && S.sceneClients >= 1")
        page.evaluate("setPlaying(false)")
        # values of d1 (mm) not run before in this server: a fresh offset each time
        stamp = (time.time_ns() // 1000) % 997
        fresh = [round(0.6 + 0.8 * i / max(args.n, 1) + stamp * 1e-6, 6) for i in range(args.n)]
        page.evaluate(WHATIF, 0.95 + stamp * 1e-6)  # warm: the first f32 request
        page.evaluate("S.whatif.latencies = []")
        new = [x for x in (page.evaluate(WHATIF, v) for v in fresh) if x is not None]
        old_vals = [round(0.7 + 0.1 * i + stamp * 1e-6 + 3e-4, 6) for i in range(args.old)]
        old = [x for x in (page.evaluate(OLD, v) for v in old_vals) if x is not None]
        browser.close()
    if not new:
        print("what-if: no measurement (the page drew nothing)", file=sys.stderr)
        return 1
    med = statistics.median(new)
    print(
        f"what-if (slider input -> last plot drawn, f32, scene open): n={len(new)} median {med:.0f} ms, "
        f"p90 {pct(new, 0.9):.0f} ms, min {min(new):.0f} ms, max {max(new):.0f} ms"
    )
    if old:
        om = statistics.median(old)
        print(
            f"old path (typed value, 300 ms debounce, JSON, plots rebuilt): n={len(old)} median {om:.0f} ms, "
            f"p90 {pct(old, 0.9):.0f} ms; ratio old/what-if {om / med:.1f}x"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
