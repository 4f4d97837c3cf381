"""Speed and scale benchmarks of apu-servo (issue 5), each figure beside its baseline and ratio.

    python -m benchmarks.run            # everything (10-20 minutes on 2 shared cores)
    python -m benchmarks.run --quick    # smaller Monte Carlo and shorter server loads
    python -m benchmarks.run --only dask --mc-cases 100000 --dask-workers 2
    python -m benchmarks.run --only single,accuracy,sweep

Sections: ``single`` (one warm simulation against scipy LSODA over a plain-Python rhs),
``accuracy`` (the fast path against scipy Radau at rtol 1e-10), ``sweep``
(1,000 cases on 2 processes), ``dask`` (Monte Carlo on a local Dask cluster of 1 and of 2
workers: CPU per case against a warm run in process; ``--mc-cases 100000`` for the figure of
issue 5), ``server`` (REST latency and throughput, 20 live clients, cold start of
``apu-servo serve``). Everything binds to 127.0.0.1 and every phase is bounded in time; the
processes started here are stopped by their own handles.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

ROWS: list[tuple[str, str, str, str, str]] = []


def row(name: str, value: str, baseline: str, ratio: str, verdict: str) -> None:
    ROWS.append((name, value, baseline, ratio, verdict))
    print(f"  {name:<52} {value:>14} {baseline:>16} {ratio:>9}  {verdict}", flush=True)


def _timeit(f: Callable[[], Any], n: int, budget: float) -> list[float]:
    f()  # warm
    out: list[float] = []
    t_stop = time.perf_counter() + budget
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
        if time.perf_counter() > t_stop and len(out) >= 3:
            break
    return out


# --- one simulation -----------------------------------------------------------------------------
def bench_single(args: argparse.Namespace) -> None:
    from model import Scenario, ServoParams, simulate
    from model.metrics import step_metrics
    from model.results import METRIC_SERIES
    from model.system import Context, integrate_iter_compiled, make_context, series_of, time_grid, warm_up

    from .baseline import CompiledRhsModel, check_against_model, run_baseline

    print("\n[single] paper preset, 3 s, rtol 1e-6, atol 1 Pa / 1e-7 m / 1e-6 m/s (median of repeats)")
    # every compiled twin in this process, as a server or a batch worker has them (until then the
    # tables and the metrics run their Python forms, which a server uses while it compiles)
    warm_up()
    p = ServoParams()
    for kind in ("feedforward_step", "angle_step"):
        sc = Scenario(kind=kind, target="80 deg", t_end=3.0)
        ctx = make_context(p, sc)
        assert check_against_model(ctx) < 1e-9
        grid = time_grid(sc.t_end)

        def baseline(ctx: Context = ctx, grid: np.ndarray = grid, sc: Scenario = sc) -> None:
            c = make_context(ctx.p, sc)
            t, X, _ = run_baseline(c, grid)
            s = series_of(t, X, c)
            {k: step_metrics(t, s[k]) for k in METRIC_SERIES}

        def base_integ(ctx: Context = ctx, grid: np.ndarray = grid) -> None:
            run_baseline(ctx, grid)

        def lib_integ(ctx: Context = ctx, grid: np.ndarray = grid) -> None:
            run_baseline(ctx, grid, CompiledRhsModel)

        def fast_integ(ctx: Context = ctx, grid: np.ndarray = grid) -> None:
            for _ in integrate_iter_compiled(ctx, grid, [], {}, chunk=len(grid)):
                pass

        def fresh(sc: Scenario = sc, counter: list[int] = [0]) -> None:  # noqa: B006
            # a parameter set never seen before: the tables are built, not taken from the cache
            counter[0] += 1
            simulate(ServoParams(Fc=8.25 + 1e-9 * counter[0]), sc)

        # interleaved, so that both sides see the same load from the other processes
        tb, tf, tbi, tfi, tfr, tli = [], [], [], [], [], []
        for f in (baseline, base_integ, fast_integ, fresh, lib_integ, lambda sc=sc: simulate(p, sc)):
            f()
        t_stop = time.perf_counter() + args.single_seconds
        while time.perf_counter() < t_stop or len(tb) < 3:
            tb += _timeit1(baseline, 1)
            tbi += _timeit1(base_integ, 1)
            tf += _timeit1(lambda sc=sc: simulate(p, sc), 10)
            tfi += _timeit1(fast_integ, 10)
            tfr += _timeit1(fresh, 10)
            tli += _timeit1(lib_integ, 2)
        for label, fast, base in (
            ("simulate(), warm", tf, tb),
            ("integration only", tfi, tbi),
            ("simulate(), new parameters (tables built)", tfr, tb),
            ("library: scipy LSODA over the compiled rhs", tli, tbi),
        ):
            f_med, b_med = statistics.median(fast), statistics.median(base)
            ratio = b_med / f_med
            best = min(base) / min(fast)
            verdict = ""
            if label == "simulate(), warm":
                verdict = f"{'met' if ratio >= 20 else 'NOT met'} (>= 20x); best-of: {best:.1f}x"
            row(
                f"{kind}: {label}", f"{f_med * 1e3:.2f} ms", f"{b_med * 1e3:.1f} ms", f"{ratio:.1f}x", verdict
            )


def _timeit1(f: Callable[[], Any], n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return out


# --- accuracy of the fast path -------------------------------------------------------------------
def bench_accuracy(args: argparse.Namespace) -> None:
    """The fast path against the tight reference of issue 5 (scipy Radau, rtol 1e-10), as in
    tests/test_fast_accuracy.py: the largest difference at any sample, beside its tolerance."""
    from model import Scenario, ServoParams, simulate

    print("\n[accuracy] fast path (Rodas4, rtol 1e-6) against scipy Radau at rtol 1e-10, paper preset, 3 s")
    p = ServoParams()
    for kind in ("feedforward_step", "angle_step"):
        sc = Scenario(kind=kind, target="80 deg", t_end=3.0)
        solver = sc.solver.model_copy(update={"method": "Radau", "rtol": 1e-10})
        tight = sc.model_copy(update={"solver": solver})
        fast, ref = simulate(p, sc), simulate(p, tight)
        dp2 = float(np.max(np.abs(fast["p2"] - ref["p2"])))
        dth = float(np.degrees(np.max(np.abs(fast["theta"] - ref["theta"]))))
        for label, err, tol, unit in (("p2", dp2, 50.0, "Pa"), ("theta", dth, 0.02, "deg")):
            verdict = "met" if err <= tol else "NOT met"
            row(
                f"{kind}: largest |difference| in {label}",
                f"{err:.2g} {unit}",
                f"{tol:g} {unit} allowed",
                f"{tol / max(err, 1e-300):.0f}x",
                f"{verdict} (<= {tol:g} {unit})",
            )


# --- a 1,000-case sweep -------------------------------------------------------------------------
def sweep_tasks(n_side: int = 10) -> tuple[list[Any], Any, Any]:
    from model import Scenario, ServoParams
    from model.sweeps import grid_cases

    base, sc = ServoParams(), Scenario(kind="feedforward_step", target="80 deg", t_end=3.0)
    vary = {
        "V": [f"{v:g} mL" for v in np.linspace(25, 125, n_side)],
        "d1": [f"{d:g} mm" for d in np.linspace(0.25, 1.25, n_side)],
        "T2": [f"{t:g} degC" for t in np.linspace(30, 230, n_side)],
    }
    cases = grid_cases(vary)
    bd, sd = base.model_dump(), sc.model_dump()
    return [(bd, c, sd, ("n",), False) for c in cases], base, sc


def run_batch(tasks: Sequence[Any]) -> tuple[list[tuple[bool, float | None]], float]:
    """Run :func:`model.sweeps.run_case` tasks sharing one base, scenario and hold as one
    :func:`model.batch.run_cases` call; keep the paper's response time, and the CPU time used."""
    from model.batch import run_cases

    c0 = time.process_time()
    base, _, scen, hold, series = tasks[0]
    rows = run_cases(base, [t[1] for t in tasks], scen, hold, series)
    out = [(bool(r["ok"]), r.get("p2.settling_time_2pct")) for r in rows]
    return out, time.process_time() - c0


def _warm() -> bool:
    from model import Scenario, ServoParams, simulate

    simulate(ServoParams(), Scenario(t_end=0.2))
    return True


def _chunks(xs: Sequence[Any], n: int) -> list[Sequence[Any]]:
    return [xs[i : i + n] for i in range(0, len(xs), n)]


def bench_sweep(args: argparse.Namespace) -> None:
    from model import ServoParams
    from model.sweeps import apply_case

    from .baseline import baseline_simulation

    print("\n[sweep] V x d1 x T2 grid, 10 x 10 x 10 = 1,000 cases, n held by d2, feedforward_step 3 s")
    tasks, _, sc = sweep_tasks()
    t0 = time.perf_counter()
    with ProcessPoolExecutor(2, mp_context=__import__("multiprocessing").get_context("spawn")) as pool:
        list(pool.map(_warm_n, range(2)))
        t_ready = time.perf_counter() - t0
        t1 = time.perf_counter()
        rows = [r for batch, _ in pool.map(run_batch, _chunks(tasks, 50)) for r in batch]
        wall = time.perf_counter() - t1
    ok = sum(1 for r in rows if r[0])
    # the baseline: the same cases through LSODA over the plain-Python rhs, timed on a sample
    rng = np.random.default_rng(0)
    sample = rng.choice(len(tasks), size=12, replace=False)
    tb = []
    for k in sample:
        params = apply_case(ServoParams(), tasks[k][1], ("n",))
        t_a = time.perf_counter()
        with contextlib.suppress(ValueError):
            baseline_simulation(params, sc)
        tb.append(time.perf_counter() - t_a)
    base_wall = statistics.mean(tb) * len(tasks) / 2  # as if spread perfectly over 2 cores
    verdict = "met" if wall <= 3.0 else "NOT met"
    row(
        "sweep 1,000 cases, 2 processes (warm pool)",
        f"{wall:.2f} s",
        f"{base_wall:.1f} s*",
        f"{base_wall / wall:.1f}x",
        f"{verdict} (<= 3 s)",
    )
    row("  pool start + warm-up (spawn, import, load compiled code)", f"{t_ready:.2f} s", "", "", "")
    row(f"  cases ok / total: {ok} / {len(tasks)}", "", "", "", "")
    print("  * baseline: mean of 12 sampled cases x 1,000 / 2 cores (a full baseline sweep takes minutes)")


def _warm_n(_: int) -> bool:
    return _warm()


# --- Monte Carlo on Dask -------------------------------------------------------------------------
MC_CASES_PER_TASK = 1000  # one task: one base, one scenario, a 1000 x 3 array; two arrays back


def mc_batch(task: tuple[Any, ...]) -> tuple[int, int, float]:
    """:func:`model.batch.run_array` on one ``(base, names, values, scenario)``: (cases, ok, the
    task's own CPU time)."""
    from model.batch import run_array

    c0 = time.process_time()
    base, names, values, scen = task
    ok, _out = run_array(base, names, values, scen)
    return len(ok), int(ok.sum()), time.process_time() - c0


def _cpu() -> float:
    return time.process_time()


def mc_problem(n: int) -> tuple[Any, Any, list[str], np.ndarray]:
    from model import Scenario, ServoParams
    from model.sweeps import monte_carlo_cases

    base, sc = ServoParams(), Scenario(kind="angle_step", target="80 deg", t_end=3.0)
    tol = {
        "p1": {"dist": "uniform", "half_width": "10 kPa"},
        "T2": {"dist": "normal", "sigma": "5 K"},
        "d1": {"dist": "uniform", "half_width": "0.02 mm"},
    }
    cases = monte_carlo_cases(base, tol, n, seed=0)
    names = list(tol)
    return base, sc, names, np.array([[c[k] for k in names] for c in cases])


def bench_dask(args: argparse.Namespace) -> None:
    """CPU per case of a Monte Carlo on a local Dask cluster (the workers' whole process CPU,
    summed over the workers, over the cases), beside the CPU of one warm run in this process."""
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        row("dask Monte Carlo", "skipped", "", "", "distributed not installed")
        return
    from model import simulate
    from model.system import warm_up

    n = args.mc_cases
    print(
        f"\n[dask] Monte Carlo, {n:,} cases (p1 +-10 kPa, T2 sigma 5 K, d1 +-0.02 mm), angle_step 3 s; "
        f"the workers' sampling profiler {args.dask_profiler}"
    )
    base, sc, names, values = mc_problem(n)
    bd, sd = base.model_dump(), sc.model_dump()
    tasks = [(bd, names, values[a : a + MC_CASES_PER_TASK], sd) for a in range(0, n, MC_CASES_PER_TASK)]
    # the baseline: one warm run in this process (the same parameters again: tables cached)
    warm_up()
    for _ in range(20):
        simulate(base, sc)
    runs = max(50, min(400, n // 100))
    c0 = time.process_time()
    for _ in range(runs):
        simulate(base, sc)
    base_cpu = (time.process_time() - c0) / runs
    row("in process: one warm run, angle_step 3 s (CPU)", f"{base_cpu * 1e3:.2f} ms", "", "", "the baseline")
    times: dict[int, float] = {}
    profiler = {"distributed.worker.profile.enabled": args.dask_profiler == "on"}  # the workers inherit it
    for workers in args.dask_workers:
        with (
            dask.config.set(profiler),
            LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=40,
            ) as cluster,
            Client(cluster) as client,
        ):
            client.run(warm_up)
            cpu0 = client.run(_cpu)
            t0 = time.perf_counter()
            res = client.gather(client.map(mc_batch, tasks, pure=False))
            times[workers] = time.perf_counter() - t0
            cpu1 = client.run(_cpu)
        cpu = sum(cpu1[w] - cpu0[w] for w in cpu1)
        done, ok, in_tasks = sum(r[0] for r in res), sum(r[1] for r in res), sum(r[2] for r in res)
        per_case = cpu / done
        # the figures: at most 1 ms a case against 0.7 ms for a warm run in process, a
        # ratio of 1.43 that a machine of another speed can check in the same run
        verdict = (
            f"{'met' if per_case <= 1e-3 else 'NOT met'} (<= 1 ms); against the warm run "
            f"{'met' if per_case / base_cpu <= 1 / 0.7 else 'NOT met'} (<= 1.43x); "
        )
        row(
            f"dask {workers} worker(s): {done:,} cases ({ok:,} ok), CPU per case",
            f"{per_case * 1e3:.2f} ms",
            f"{base_cpu * 1e3:.2f} ms",
            f"{per_case / base_cpu:.2f}x",
            verdict + f"wall {times[workers]:.1f} s, {cpu / times[workers]:.2f} cores busy, "
            f"load avg {os.getloadavg()[0]:.1f}",
        )
        row(
            "  of which inside the tasks (the cases themselves)",
            f"{in_tasks / done * 1e3:.2f} ms",
            f"{base_cpu * 1e3:.2f} ms",
            f"{in_tasks / done / base_cpu:.2f}x",
            f"the rest, {(cpu - in_tasks) / times[workers] * 1e3:.0f} ms of CPU a second of wall: Dask's own",
        )
    if 1 in times and 2 in times:
        speedup = times[1] / times[2]
        verdict = "met" if speedup >= 1.7 else "NOT met"
        row(
            "dask scaling, 2 workers against 1 (wall)",
            f"{speedup:.2f}x",
            "2.00x ideal",
            f"{speedup / 2:.0%}",
            f"{verdict} (>= 1.7x)",
        )
    print("  (CPU per case: the workers' whole process CPU during the run, Dask's own included, summed")
    print("   over the workers, over the cases; ratio: against the warm in-process run. Cores busy")
    print("   below the workers' count means other processes held the cores, not that work serialised)")


# --- the server -----------------------------------------------------------------------------------
def bench_server(args: argparse.Namespace) -> None:
    from . import server_load

    server_load.run_all(args, row)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="5,000 Monte Carlo cases, shorter server loads")
    ap.add_argument(
        "--mc-cases", type=int, default=None, help="Monte Carlo cases (default 20,000; issue 5: 100000)"
    )
    ap.add_argument(
        "--dask-workers", default="1,2", help="the Dask clusters to run, by worker count (default 1,2)"
    )
    ap.add_argument(
        "--dask-profiler",
        choices=("off", "on"),
        default="off",
        help="Dask's sampling profiler in the workers: off, as docs/tools.md recommends for batch "
        "workers (it samples every thread's stack every 10 ms), or on (Dask's default)",
    )
    ap.add_argument("--only", default="single,accuracy,sweep,dask,server", help="comma-separated sections")
    ap.add_argument("--single-seconds", type=float, default=None, help="time spent on each single figure")
    args = ap.parse_args(argv)
    if args.mc_cases is None:
        args.mc_cases = 5_000 if args.quick else 20_000
    args.dask_workers = [int(w) for w in str(args.dask_workers).split(",") if w.strip()]
    if args.single_seconds is None:
        args.single_seconds = 4.0 if args.quick else 12.0
    import numba
    import scipy

    print(
        f"apu-servo benchmarks: Python {platform.python_version()}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}, numba {numba.__version__}, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f} (the machine is shared: figures are noisy)"
    )
    print(f"  {'figure':<52} {'value':>14} {'baseline':>16} {'ratio':>9}  target")
    t0 = time.perf_counter()
    sections = {
        "single": bench_single,
        "accuracy": bench_accuracy,
        "sweep": bench_sweep,
        "dask": bench_dask,
        "server": bench_server,
    }
    for name in args.only.split(","):
        sections[name.strip()](args)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
