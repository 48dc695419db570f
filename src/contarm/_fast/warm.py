"""The compile cache of the fast path: is it warm, warming it, and saying so.

numba compiles the kernels on their first call and caches them on disk (``cache=True``); the
first run on an empty cache pays the compilation (about a minute and a half on a 2-core machine,
see BENCHMARKS.md).  The command line does not make a new user wait for it: when the cache is not
known to be warm, ``contarm run`` plans that run on the numpy twin (the same trajectory, to
rounding, in a few seconds), says so on stderr, and starts this module in a background process
(``python -m contarm._fast.warm``) that compiles every entry point and then writes a marker.  Later
runs find the marker and use the compiled path.  :func:`notice_compiles` prints one line on
stderr whenever numba compiles (not when it loads from the cache) so that compilation is never
silent either way.

``CONTARM_WARMUP`` chooses: ``background`` (the default, above), ``inline`` (compile in this
process, the run then waits for it) or ``off`` (the numpy twin on a cold cache, nothing started).

The marker's name holds a hash of the kernels' sources and of the numba, numpy and Python
versions: editing a kernel or upgrading numba makes the cache cold again.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
NOTICE = "compiling the fast path — first run only"


def _key() -> str:
    import numba
    import numpy

    h = hashlib.sha256()
    for p in sorted(HERE.rglob("*.py")):
        h.update(p.relative_to(HERE).as_posix().encode())
        h.update(p.read_bytes())
    h.update(f"{numba.__version__} {numpy.__version__} {sys.version} {os.environ.get('NUMBA_CACHE_DIR', '')}".encode())
    return h.hexdigest()[:16]


def _marker_dir() -> Path:
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env)
    d = HERE / "__pycache__"
    try:
        d.mkdir(exist_ok=True)
        if os.access(d, os.W_OK):
            return d
    except OSError:
        pass
    return Path.home() / ".cache" / "contarm"


def marker() -> Path:
    return _marker_dir() / f"contarm-warm-{_key()}.json"


def is_warm() -> bool:
    """Whether a warm-up (or a compiled run) has filled the cache for these sources."""
    try:
        return marker().is_file()
    except OSError:
        return False


def mark_warm(seconds: float | None = None) -> None:
    try:
        m = marker()
        m.parent.mkdir(parents=True, exist_ok=True)
        m.write_text(json.dumps({"compile_seconds": seconds, "when": time.time()}))
    except OSError:
        pass


def start_background_warmup() -> bool:
    """Start ``python -m contarm._fast.warm`` detached, unless one is already running (a lock
    file younger than 15 minutes naming a live process: the compiler's own; a compiler that was
    killed leaves a lock naming a dead one, which does not hold).  Returns whether one was started."""
    lock = marker().with_suffix(".lock")
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        if lock.exists() and time.time() - lock.stat().st_mtime < 900 and _alive(lock):
            return False
        lock.write_text(f"{_host()}:{os.getpid()}")  # (this process until the compiler's is known)
        proc = subprocess.Popen(
            [sys.executable, "-m", "contarm._fast.warm"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            env={**os.environ, "CONTARM_WARM_LOCK": str(lock)},
        )
        lock.write_text(f"{_host()}:{proc.pid}")
    except OSError:
        return False
    return True


def _host() -> str:
    import socket

    return socket.gethostname().replace(":", "_")


def _alive(lock: Path) -> bool:
    """Whether the process a lock file (``host:pid``) names is running; a lock of another host (a
    cache folder shared between machines) or unreadable counts as held."""
    try:
        host, _, pid_text = lock.read_text().strip().rpartition(":")
        pid = int(pid_text)
    except (OSError, ValueError):
        return True
    if host and host != _host():
        return True
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # (another user's process: it exists)
        return True
    return True


_LISTENER = None


def notice_compiles(stream=None):
    """Print :data:`NOTICE` on ``stream`` (default: the ``sys.stderr`` of the moment) at the first
    numba compilation of a kernel of this package in this process (loads from the disk cache print
    nothing).  With the default stream, registered once per process; returns the listener
    (``numba.core.event.unregister("numba:compile", listener)`` removes it)."""
    global _LISTENER
    from numba.core import event

    if stream is None and _LISTENER is not None:
        return _LISTENER

    class _Notice(event.Listener):
        done = False

        def on_start(self, ev):
            func = getattr(ev.data.get("dispatcher"), "py_func", None)
            if not self.done and getattr(func, "__module__", "").startswith("contarm."):
                self.done = True
                out = sys.stderr if stream is None else stream
                try:
                    out.write(NOTICE + "\n")
                    out.flush()
                except (ValueError, OSError):  # a stream closed meanwhile (a test's capture): no notice
                    pass

        def on_end(self, ev):
            pass

    listener = _Notice()
    event.register("numba:compile", listener)
    if stream is None:
        _LISTENER = listener
    return listener


def warm_up() -> float:
    """Compile (or load) every entry point of the fast path; returns the seconds taken."""
    t0 = time.perf_counter()
    import numpy as np

    import contarm
    from contarm.planning import Planner

    sc = contarm.example("paper-tube")
    planner = Planner(sc, "numba")
    planner.run()
    fb = planner.fast
    q = sc.arm.start
    fb.step(q, 0.0, np.asarray(sc.targets[0], dtype=float))
    fb.clearance_many(np.atleast_2d(q), 0.0)
    ctl = contarm.Controller.from_scenario(sc, "numba")  # the controller's entry points (a real arm's loop)
    ctl.step(q, np.full(ctl.readings_shape, np.inf), sc.targets[0], 0.0)
    ideal = contarm.Controller.from_scenario(sc.with_settings(sensing={"mode": "ideal"}), "numba")
    ideal.step(q, (np.array([1.0]), np.array([0.02]), np.array([[1.0, 0.0, 0.0]])), sc.targets[0], 0.0)
    # the mesh kernels as contarm.world.Mesh calls them from Python (the compiled world's mesh
    # branches are compiled above: its record has the same types with or without meshes)
    from contarm.world import Mesh

    tet = Mesh([[0.1, 0, 0.3], [0, 0.1, 0.3], [0, 0, 0.4], [0, 0, 0.3]], [[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    tet.distance(np.zeros((1, 3)))
    tet.sector_distances(np.zeros((1, 3)), np.eye(3)[None], np.zeros(1), 0.5, max_distance=0.5)
    return time.perf_counter() - t0


def main() -> int:
    lock = os.environ.get("CONTARM_WARM_LOCK")
    try:
        mark_warm(warm_up())
    finally:
        if lock:
            try:
                Path(lock).unlink()
            except OSError:
                pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
