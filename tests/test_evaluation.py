"""Evaluation sweeps: generators, metrics, determinism locally and on a Dask LocalCluster, the CLI."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import contarm
from contarm.evaluation import (
    COLUMNS,
    FAMILIES,
    SUITES,
    feasible,
    generate,
    metrics,
    read_results,
    run_tasks,
    summarise,
    tasks_for,
    wilson,
)
from contarm.evaluation._families import NEAR_KINDS, TRAP_KINDS
from contarm.planning import PlanResult

TIMING = {"step_time_median", "step_time_p99", "wall_time", "planning_time"}


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


@pytest.mark.parametrize("family", [f for f in FAMILIES if f != "traps"])
def test_generators_are_seeded_and_feasible(family):
    a, b = generate(family, 3), generate(family, 3)
    assert a == b
    assert a != generate(family, 4)
    ok, free = feasible(a)
    assert ok and free.reached == 20
    sc = contarm.Scenario.from_dict(a)  # valid against the schema
    assert len(sc.targets) == 20 and len(sc.obstacles) >= 1
    from contarm.world import clearance

    assert clearance(sc.arm, sc.arm.start, sc.obstacles, 0.0).value >= 0.05


@pytest.mark.skipif(not contarm.planning.ompl_available(), reason="the plan extra (ompl) is not installed")
def test_trap_scenes_are_seeded_and_solved_by_the_global_planner():
    from contarm.evaluation._families import solved_globally

    a = generate("traps", 2)
    assert a == generate("traps", 2) and a != generate("traps", 3)
    assert a["description"].startswith("trap: ")
    res = solved_globally(a)
    assert res.success and res.global_plans >= 1
    sc = contarm.Scenario.from_dict(a)
    from contarm.world import clearance

    assert clearance(sc.arm, sc.arm.start, sc.obstacles, 0.0).value >= 0.025


def test_feasibility_check_rejects_unreachable_targets():
    d = generate("spheres", 0)
    d["targets"][5] = [1.5, 0.0, 0.3]
    ok, free = feasible(d)
    assert not ok and free.reached == 5


def test_metrics_against_a_hand_computed_trajectory():
    d = contarm.scenarios.example_dict("paper-tube")
    d["targets"] = [[0.0, 0.0, 0.5], [0.1, 0.0, 0.5]]
    sc = contarm.Scenario.from_dict(d)
    dt = sc.controller["dt"]
    q = np.zeros((4, 12))
    q[1, 0], q[2, 0], q[3, 11] = 0.01, 0.03, 0.05  # joint speeds 0.5, 1.0, 1.5 (l1_1 back) and 2.5 (z)
    tip = np.array([[0, 0, 0.45], [0, 0, 0.48], [0.04, 0, 0.48], [0.04, 0, 0.51]])
    res = PlanResult(
        scenario="hand", joint_names=sc.arm.joint_names, t=dt * np.arange(4), q=q, tip=tip,
        target=np.array([0, 0, 1, 1]), clearance=np.array([0.06, 0.03, 0.02, 0.004]), active=np.zeros(4, int),
        saturated=np.zeros(4, int), events=[], targets=np.asarray(sc.targets), reached=1, restarts=2,
        collided=True, closest_distance=0.06, wall_time=0.1, message="m", step_times=np.array([1e-5, 2e-5, 4e-5]),
    )  # fmt: skip
    m = metrics(res, sc)
    err = np.array([0.05, 0.02, np.hypot(0.06, 0.02), np.hypot(0.06, 0.01)])
    assert m["rms_tip_error"] == pytest.approx(np.sqrt(np.mean(err**2)))
    assert m["max_tip_error"] == pytest.approx(err.max())
    assert m["tip_path_length"] == pytest.approx(0.03 + 0.04 + 0.03)
    assert m["time_below_rc"] == pytest.approx(2 * dt)  # 0.02 and 0.004 are below r_c = 0.025
    assert m["peak_joint_speed"] == pytest.approx(0.05 / dt)
    assert m["min_clearance"] == pytest.approx(0.004) and m["collided"] and not m["success"]
    assert m["step_time_median"] == pytest.approx(2e-5) and m["steps"] == 3 and m["restarts"] == 2


def test_wilson_interval():
    lo, hi = wilson(0, 2)
    assert lo == 0.0 and hi == pytest.approx(0.6576, abs=1e-3)
    lo, hi = wilson(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)


def test_local_runs_are_deterministic_and_summarised():
    tasks = tasks_for("smoke", families=("spheres", "moving"), seeds=2)
    a = run_tasks(tasks, workers=1)
    b = run_tasks(tasks, workers=2)
    assert _strip(a) == _strip(b)
    assert [(r["family"], r["seed"], r["variant"]) for r in a] == tasks
    s = summarise(a)
    cell = s["families"]["spheres"]["distance"]
    assert cell["runs"] == 2 and 0 <= cell["ci95"][0] <= cell["success_rate"] <= cell["ci95"][1] <= 1
    # the baseline exists to fail: avoidance must make a difference somewhere
    rate = {v: np.mean([r["success"] for r in a if r["variant"] == v]) for v in ("distance", "no-avoidance")}
    assert rate["distance"] > rate["no-avoidance"]


def test_dask_local_cluster_gives_the_local_results():
    distributed = pytest.importorskip("dask.distributed")
    tasks = tasks_for("smoke", families=("tube", "moving"), seeds=1)
    local = run_tasks(tasks, workers=1)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = run_tasks(tasks, scheduler=cluster.scheduler_address)
    assert _strip(remote) == _strip(local)


def test_bench_command_smoke_suite(tmp_path):
    out = tmp_path / "bench"
    r = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "bench", "--suite", "smoke", "--out", str(out), "--workers", "2",
         "--seeds", "1"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == COLUMNS
    smoke = SUITES["smoke"]["variants"]
    assert len(rows) == len(FAMILIES) * len(smoke)
    assert (
        {r["variant"] for r in rows}
        == set(smoke)
        >= {"paper", "qp", "qp-ideal", "no-avoidance", "hybrid", "hybrid-ideal", "reactive"}
    )
    assert {r["family"] for r in rows} == set(FAMILIES) and {"traps", "near"} <= set(FAMILIES)
    kinds = {r["family"]: r["scene"] for r in rows}
    assert kinds["traps"].split(": ")[1] in TRAP_KINDS and kinds["near"].split(": ")[1] in NEAR_KINDS
    back = read_results(out / "results.csv")  # the rows with their types back, the scene column a string
    assert len(back) == len(rows) and {r["scene"] for r in back} == {r["scene"] for r in rows}
    assert isinstance(back[0]["steps"], int) and isinstance(back[0]["min_clearance"], float)
    summary = json.loads((out / "summary.json").read_text())
    for fam in FAMILIES:
        for var in ("paper", "no-avoidance"):
            cell = summary["families"][fam][var]
            assert {"runs", "success_rate", "ci95"} <= set(cell)
    assert (out / "success_rate.png").stat().st_size > 5000 and (out / "clearance.png").stat().st_size > 5000
    assert "| family | variant |" in (out / "summary.md").read_text()
    bad = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "bench", "--families", "lava"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "--families" in bad.stderr and "Traceback" not in bad.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "bench", "--variants", "paper,lava"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "--variants" in bad.stderr and "'lava'" in bad.stderr


def _children(pid: int) -> set[int]:
    kids = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.add(int(stat.parent.name))
    return kids


def _running(pid: int) -> bool:
    """``pid`` exists and is not a zombie (an orphan's is reaped by whatever runs as pid 1)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in "ZX"
    except OSError:
        return False


def _bench_on_two_workers(out: Path):
    """A long bench (400 scenes) started on 2 workers, once both workers run: ``(process, pids)``."""
    p = subprocess.Popen(
        [sys.executable, "-m", "contarm.cli", "bench", "--families", "tube", "--variants", "paper",
         "--seeds", "400", "--workers", "2", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    t0 = time.monotonic()
    kids: set[int] = set()
    while len(kids) < 2 and time.monotonic() - t0 < 300 and p.poll() is None:
        time.sleep(0.2)
        kids = _children(p.pid)
    assert len(kids) >= 2, p.communicate()
    time.sleep(1.0)
    return p, kids


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_terminated_bench_ends_its_workers(tmp_path):
    """SIGTERM to a bench running on a pool: exit 130 within seconds, no worker left running (a
    terminated bench left them computing on), nothing written."""
    out = tmp_path / "b"
    p, kids = _bench_on_two_workers(out)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    time.sleep(0.5)
    assert not [k for k in kids if _running(k)]
    assert not out.exists() and "Traceback" not in err


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_killed_worker_ends_the_bench(tmp_path):
    """A worker killed under the bench (SIGKILL: the out-of-memory killer) ends it with an error
    within seconds, not a hang waiting for that worker's scene; nothing written."""
    out = tmp_path / "b"
    p, kids = _bench_on_two_workers(out)
    os.kill(min(kids), signal.SIGKILL)
    _, err = p.communicate(timeout=60)
    said = [ln for ln in err.splitlines() if ln and not ln.startswith("bench: ")]  # (progress lines aside)
    assert p.returncode not in (0, 130) and len(said) == 1 and said[0].startswith("contarm: "), err
    assert not out.exists()
    time.sleep(0.5)
    assert not [k for k in kids if _running(k)]


def test_bench_progress_lines_in_a_log(tmp_path):
    out = tmp_path / "b"
    r = subprocess.run(
        [sys.executable, "-m", "contarm.cli", "bench", "--families", "spheres", "--variants", "paper",
         "--seeds", "10", "--workers", "2", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("bench: ")]
    assert len(lines) == 10 and lines[-1].startswith("bench: 10/10 runs")
