"""Evaluation sweeps (SPEC section 8): scene families x planner variants, metrics, statistics,
run on the local cores or on a Dask distributed cluster with identical results.

A task is ``(family, seed, variant)``; :func:`run_task` builds the scene from its seed, applies the
variant, plans with per-step timing and returns one row of metrics.  Rows are sorted by
``(family, seed, variant)``, so where the tasks ran does not change the results (timings aside).
"""

from __future__ import annotations

import csv
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ._families import FAMILIES, generate

_REACTIVE = {"mode": "reactive"}

#: variant name -> (sensing overrides, controller overrides[, planning overrides]).  The law and
#: sensing variants run the reactive loop alone (``planning.mode: reactive``), so that they compare
#: laws; ``hybrid`` is the default planner (distance law, global plans where a target is given up)
#: and ``reactive`` the same law without them; ``hybrid-ideal`` the default planner with ideal sensing.
VARIANTS: dict[str, tuple[dict, ...]] = {
    "paper": ({}, {"law": "paper"}, _REACTIVE),
    "distance": ({}, {"law": "distance"}, _REACTIVE),
    "chiaverini": ({}, {"law": "chiaverini"}, _REACTIVE),
    "ideal": ({"mode": "ideal"}, {"law": "distance"}, _REACTIVE),
    "bands-q4-s4": ({"bands": 4, "sensors_per_band": 4}, {"law": "distance"}, _REACTIVE),
    "bands-q12-s12": ({"bands": 12, "sensors_per_band": 12}, {"law": "distance"}, _REACTIVE),
    "no-recovery": ({}, {"law": "distance", "recovery": False}, _REACTIVE),
    "no-avoidance": ({}, {"avoidance": False}, _REACTIVE),
    "hybrid": ({}, {"law": "distance"}, {"mode": "hybrid", "time_limit": 60.0}),  # the check budget decides
    "hybrid-ideal": ({"mode": "ideal"}, {"law": "distance"}, {"mode": "hybrid", "time_limit": 60.0}),
    "reactive": ({}, {"law": "distance"}, _REACTIVE),
    "qp": ({}, {"law": "qp"}, _REACTIVE),
    "qp-ideal": ({"mode": "ideal"}, {"law": "qp"}, _REACTIVE),
}

SUITES = {
    "smoke": {
        "seeds": 2,
        "variants": ("paper", "distance", "qp", "qp-ideal", "no-avoidance", "hybrid", "hybrid-ideal", "reactive"),
    },
    "full": {"seeds": 200, "variants": tuple(VARIANTS)},
}

COLUMNS = [
    "family", "seed", "variant", "success", "reached", "targets", "collided", "min_clearance", "steps",
    "step_time_median", "step_time_p99", "restarts", "time_below_rc", "rms_tip_error", "max_tip_error",
    "tip_path_length", "peak_joint_speed", "sim_time", "wall_time", "global_plans", "planning_time", "message", "scene",
]  # fmt: skip


def metrics(result, scenario) -> dict[str, Any]:
    """The per-run metrics of one plan (see the module docstring of :mod:`contarm.evaluation`)."""
    c = scenario.controller
    dt = float(c["dt"])
    targets = np.asarray(scenario.targets)
    err = np.linalg.norm(result.tip - targets[np.minimum(result.target, len(targets) - 1)], axis=1)
    dq = np.abs(np.diff(result.q, axis=0)) / dt if len(result.q) > 1 else np.zeros((1, result.q.shape[1]))
    st = result.step_times
    mc = result.min_clearance
    return {
        "success": bool(result.success),
        "reached": int(result.reached),
        "targets": int(len(targets)),
        "collided": bool(result.collided),
        "min_clearance": float(mc) if np.isfinite(mc) else float("nan"),
        "steps": int(result.steps),
        "step_time_median": float(np.median(st)) if len(st) else float("nan"),
        "step_time_p99": float(np.percentile(st, 99)) if len(st) else float("nan"),
        "restarts": int(result.restarts),
        "time_below_rc": float(dt * np.sum(result.clearance[1:] < c["critical_distance"])),
        "rms_tip_error": float(np.sqrt(np.mean(err**2))),
        "max_tip_error": float(err.max()),
        "tip_path_length": float(np.sum(np.linalg.norm(np.diff(result.tip, axis=0), axis=1))),
        "peak_joint_speed": float(dq.max()) if dq.size else 0.0,
        "sim_time": float(result.t[-1]),
        "wall_time": float(result.wall_time),
        "global_plans": int(result.global_plans),
        "planning_time": float(result.planning_time),
        "message": result.message,
    }


def scenario_for(family: str, seed: int, variant: str, base: dict | None = None):
    import copy

    from ..scenarios import Scenario

    d = copy.deepcopy(base) if base is not None else generate(family, seed)
    sens, ctrl, *plan_ = VARIANTS[variant]
    d["sensing"] = {**d.get("sensing", {}), **sens}
    d["controller"] = {**d.get("controller", {}), **ctrl}
    if plan_:
        d["planning"] = {**d.get("planning", {}), **plan_[0]}
    return Scenario.from_dict(d)


def run_task(task: tuple[str, int, str], base: dict | None = None) -> dict[str, Any]:
    """Plan one ``(family, seed, variant)`` and return its row (``base``: the scene, if generated)."""
    from ..planning import plan

    family, seed, variant = task
    sc = scenario_for(family, seed, variant, base)
    res = plan(sc, timing=True)
    return {"family": family, "seed": int(seed), "variant": variant, **metrics(res, sc), "scene": sc.description}


def run_scene(tasks: list[tuple[str, int, str]]) -> list[dict[str, Any]]:
    """All the variants of one scene: the scene is generated once."""
    family, seed, _ = tasks[0]
    base = generate(family, seed)
    return [run_task(t, base) for t in tasks]


def _by_scene(tasks):
    groups: dict[tuple[str, int], list] = {}
    for t in tasks:
        groups.setdefault((t[0], t[1]), []).append(t)
    return list(groups.values())


def tasks_for(suite: str, families=FAMILIES, seeds: int | None = None, variants=None) -> list[tuple[str, int, str]]:
    cfg = SUITES[suite]
    n = cfg["seeds"] if seeds is None else seeds
    vs = cfg["variants"] if variants is None else variants
    return [(f, s, v) for f in families for s in range(n) for v in vs]


def _progress(done: int, total: int, t0: float, seen: dict | None = None) -> None:
    """A bar on a terminal; elsewhere (a log file) one line per tenth of the runs, given ``seen``
    (the caller's dict: the last tenth said)."""
    el = time.perf_counter() - t0
    eta = el / max(done, 1) * (total - done)
    if not sys.stderr.isatty():
        tenth = 10 * done // max(total, 1)
        if seen is not None and tenth > seen.get("tenth", 0):
            seen["tenth"] = tenth
            sys.stderr.write(f"bench: {done}/{total} runs, {el:.0f} s, ~{eta:.0f} s left\n")
            sys.stderr.flush()
        return
    w = 30
    k = int(w * done / max(total, 1))
    sys.stderr.write(f"\rbench [{'#' * k}{'.' * (w - k)}] {done}/{total} runs, {el:.0f} s, ~{eta:.0f} s left ")
    sys.stderr.flush()
    if done == total:
        sys.stderr.write("\n")


def _worker_init() -> None:
    """A bench worker leaves Ctrl-C to the command (which ends the pool), and SIGTERM and SIGHUP
    (the command's handlers, inherited) to their default action: it ends."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, signal.SIG_DFL)


def _end_workers(ex) -> None:
    """End an executor's workers now (its own shutdown waits for the scene each is computing)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())  # (shutdown forgets them)
    for proc in procs:
        proc.terminate()
    ex.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.join(5)


def run_tasks(tasks, workers: int | None = None, scheduler: str | None = None) -> list[dict[str, Any]]:
    """Run tasks locally (a process pool of ``workers``, default the cores) or on the Dask cluster
    at ``scheduler`` (``tcp://host:port``); rows come back sorted by task."""
    t0 = time.perf_counter()
    groups = _by_scene(tasks)
    total = len(tasks)
    rows: list[dict[str, Any]] = []
    seen: dict[str, int] = {}
    if scheduler:
        from dask.distributed import Client, as_completed

        with Client(scheduler, timeout="30s") as client:
            futures = client.map(run_scene, groups, pure=False)
            for fut in as_completed(futures):
                rows.extend(fut.result())
                _progress(len(rows), total, t0, seen)
    else:
        workers = workers or os.cpu_count() or 1
        if workers <= 1:
            for g in groups:
                rows.extend(run_scene(g))
                _progress(len(rows), total, t0, seen)
        else:
            from concurrent.futures import ProcessPoolExecutor, as_completed

            # leaving by an error, Ctrl-C or SIGTERM ends the workers (the executor's own exit
            # waited for every queued scene, and a terminated bench left its workers running on);
            # a worker that dies (killed, out of memory) breaks the pool: BrokenProcessPool, no hang
            ex = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)
            try:
                for fut in as_completed([ex.submit(run_scene, g) for g in groups]):
                    rows.extend(fut.result())
                    _progress(len(rows), total, t0, seen)
            except BaseException:
                _end_workers(ex)
                raise
            ex.shutdown()
    order = {t: i for i, t in enumerate(tasks)}
    rows.sort(key=lambda r: order[(r["family"], r["seed"], r["variant"])])
    return rows


def wilson(k: int, n: int, z: float = 1.959964) -> list[float]:
    """The Wilson score 95 % interval of a success rate k/n."""
    if n == 0:
        return [float("nan"), float("nan")]
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [max(0.0, mid - half), min(1.0, mid + half)]


def summarise(rows) -> dict[str, Any]:
    fams: dict[str, dict[str, Any]] = {}
    for fam in dict.fromkeys(r["family"] for r in rows):
        fams[fam] = {}
        for var in dict.fromkeys(r["variant"] for r in rows if r["family"] == fam):
            rs = [r for r in rows if r["family"] == fam and r["variant"] == var]
            k = sum(r["success"] for r in rs)

            def med(key, rs=rs):
                v = [r[key] for r in rs if r[key] == r[key]]
                return float(np.median(v)) if v else None

            fams[fam][var] = {
                "runs": len(rs),
                "success_rate": k / len(rs),
                "ci95": wilson(k, len(rs)),
                "collision_rate": sum(r["collided"] for r in rs) / len(rs),
                "reached_all_rate": sum(r["reached"] == r["targets"] for r in rs) / len(rs),
                "median_min_clearance": med("min_clearance"),
                "median_steps": med("steps"),
                "median_restarts": med("restarts"),
                "median_time_below_rc": med("time_below_rc"),
                "median_step_time": med("step_time_median"),
                "median_step_time_p99": med("step_time_p99"),
                "global_plans": int(sum(r.get("global_plans", 0) for r in rs)),
            }
    return {"families": fams}


def markdown(summary) -> str:
    lines = [
        "| family | variant | runs | success | 95% CI | collisions | all reached | median min clearance (mm) | median steps | median step time (µs) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for fam, vs in summary["families"].items():
        for var, s in vs.items():
            mc = s["median_min_clearance"]
            stt = s["median_step_time"]
            lines.append(
                f"| {fam} | {var} | {s['runs']} | {s['success_rate']:.1%} | [{s['ci95'][0]:.1%}, {s['ci95'][1]:.1%}] | "
                f"{s['collision_rate']:.1%} | {s['reached_all_rate']:.1%} | {'-' if mc is None else f'{mc * 1000:.1f}'} | "
                f"{s['median_steps']:.0f} | {'-' if stt is None else f'{stt * 1e6:.0f}'} |"
            )
    return "\n".join(lines) + "\n"


def plots(rows, summary, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = list(summary["families"])
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(fams) * len(variants) / 3), 4))
    w = 0.8 / len(variants)
    for j, v in enumerate(variants):
        rates = [summary["families"][f].get(v, {}).get("success_rate", np.nan) for f in fams]
        lo = [summary["families"][f].get(v, {}).get("ci95", [np.nan])[0] for f in fams]
        hi = [summary["families"][f].get(v, {}).get("ci95", [np.nan, np.nan])[1] for f in fams]
        x = np.arange(len(fams)) + j * w
        ax.bar(x, rates, w, label=v)
        yerr = np.clip([np.subtract(rates, lo), np.subtract(hi, rates)], 0.0, None)  # rounding at 0 and 1
        ax.errorbar(x, rates, yerr=yerr, fmt="none", ecolor="k", lw=0.8)
    ax.set_xticks(np.arange(len(fams)) + 0.4 - w / 2, fams)
    ax.set_ylabel("success rate (95% CI)")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "success_rate.png", dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, len(fams), figsize=(4 * len(fams), 4), squeeze=False)
    for a, f in zip(axes[0], fams, strict=True):
        data = [[r["min_clearance"] * 1000 for r in rows if r["family"] == f and r["variant"] == v] for v in variants]
        a.boxplot(data, tick_labels=variants)
        a.axhline(5.0, color="tab:red", ls="--", lw=0.8)
        a.set_title(f)
        a.set_ylabel("min clearance (mm)")
        a.tick_params(axis="x", rotation=60, labelsize=7)
    fig.tight_layout()
    fig.savefig(out / "clearance.png", dpi=110)
    plt.close(fig)


def read_results(path) -> list[dict[str, Any]]:
    """Rows of a ``results.csv`` with their types back (for re-summarising a finished sweep)."""
    ints = {"seed", "reached", "targets", "steps", "restarts", "global_plans"}
    bools = {"success", "collided"}
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in ints:
                    row[k] = int(v)
                elif k in bools:
                    row[k] = v == "True"
                elif k in ("family", "variant", "message", "scene"):
                    row[k] = v
                else:
                    row[k] = float(v)
            out.append(row)
    return out


def write_results(rows, out_dir) -> dict[str, Any]:
    """``results.csv``, ``summary.json``, ``summary.md`` and the plots into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in COLUMNS})
    summary = summarise(rows)
    from ..io import dumps_json

    (out / "summary.json").write_text(dumps_json(summary))
    (out / "summary.md").write_text(markdown(summary))
    plots(rows, summary, out)
    return summary
