"""Speed of the engineering tools: the stability map and the controller tuning.

    python -m benchmarks.tools             # the 50 x 50 V x d1 map on 2 processes, and tune
    python -m benchmarks.tools --side 20   # a smaller map

Figures are printed, never asserted: the machine's cores are shared.
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter
from collections.abc import Sequence

import numpy as np


def bench_map(side: int, workers: int) -> None:
    from model import Scenario, ServoParams
    from model.stability import map_cases, stability_map

    base, sc = ServoParams(), Scenario(kind="angle_step", target="80 deg", t_end=3.0)
    cases = [
        {"V": float(v), "d1": float(d)}
        for v in np.linspace(25e-6, 125e-6, side)
        for d in np.linspace(0.25e-3, 1.25e-3, side)
    ]
    map_cases(base, cases[:1], sc, ("n",))  # the compiled path loaded (from its cache)
    sample = cases[:: max(1, len(cases) // 100)]
    c0 = time.process_time()
    map_cases(base, sample, sc, ("n",))
    cpu = (time.process_time() - c0) / len(sample)
    print(f"  map: {1e3 * cpu:.2f} ms of CPU a case (a serial sample of {len(sample)}): "
          f"{cpu * len(cases) / workers:.2f} s for {len(cases)} cases on {workers} free cores")  # fmt: skip
    t0 = time.perf_counter()
    rows = stability_map(base, sc, cases, hold=("n",), workers=workers)
    wall = time.perf_counter() - t0
    counts = Counter(r["class"] for r in rows)
    print(f"  map {side} x {side} (V x d1, n held) on {workers} processes: {wall:.2f} s wall, "
          f"{1e3 * wall / len(rows):.2f} ms a case; classes {dict(counts)}")  # fmt: skip


def bench_tune() -> None:
    from model import ServoParams
    from model.tune import tune

    p = ServoParams(V=125e-6)
    tune(p, math.radians(80))  # warm
    t0 = time.perf_counter()
    out = tune(p, math.radians(80))
    wall = time.perf_counter() - t0
    print(f"  tune V = 125 mL at 80 deg: {wall:.2f} s wall ({out['screened']} gains screened, "
          f"{out['verified']} steps verified), meets spec: {out['meets_spec']}")  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.tools")
    ap.add_argument("--side", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-tune", action="store_true")
    args = ap.parse_args(argv)
    print("[tools]")
    bench_map(args.side, args.workers)
    if not args.skip_tune:
        bench_tune()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
