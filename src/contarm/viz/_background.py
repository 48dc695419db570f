"""Pictures drawn in a process forked before the run plans, so that importing matplotlib (and
plotly) overlaps the planning instead of following it.

:class:`PictureWorker` forks when it is made (the scenario already loaded; besides the caller's
thread only native ones, e.g. OpenBLAS's idle pool, which register their own fork handlers): the
child imports the drawing modules, then waits for one job, the plan's result and the files to
draw, sent through a pipe when the plan is done; it draws them straight into the parent's staged
temporary files (:attr:`contarm.io.OutputSet.in_place`), sends back ``None`` or the error, and
exits.  The scenario is not sent: the child has it from the fork.  On the command line this takes
what ``--plot`` adds to a paper-tube run from the import plus the drawing (0.65 s median, drawn in
the run's process) to the drawing alone (0.44 s; BENCHMARKS.md, session 11).

Only where ``os.fork`` is safe for this (Linux: macOS's system libraries are not fork-safe, and
Windows has no fork); elsewhere, or with ``CONTARM_PICTURES=inline``, :func:`picture_worker`
returns None and the caller draws in its own process.  SIGINT, SIGTERM and SIGHUP are blocked across
the fork; the child then ignores SIGINT and takes SIGTERM's and SIGHUP's defaults (the parent owns Ctrl-C).  The
parent kills the child (SIGKILL) when it stops waiting for it — an interrupt, an error, a plan
that never came to its pictures — before its staging removes the temporaries, so nothing the
child was writing is left; the child is also killed with its parent (``PR_SET_PDEATHSIG``).  The
child never returns into the parent's code: whatever happens in it ends in ``os._exit``.
"""

from __future__ import annotations

import os
import pickle
import sys

#: the drawing functions a job may name (module contarm.viz)
KINDS = ("plot", "animate", "html")


def draw_jobs(result, scenario, jobs) -> None:
    """Draw ``jobs`` (``(kind, path, keyword arguments)``, ``kind`` among :data:`KINDS`) of a plan's
    ``result``: in the worker, or in the caller's process when there is none.  (The functions are
    looked up when called: a test's replacement of one is what runs.)"""
    from . import animate_result, plot_result, write_html

    draw = {"plot": plot_result, "animate": animate_result, "html": write_html}
    for kind, path, kwargs in jobs:
        draw[kind](result, scenario, path, **kwargs)


class PictureError(RuntimeError):
    """A picture failed in the worker and its exception could not be sent back as it was."""


def _read_all(fd: int) -> bytes:
    chunks = []
    while True:
        b = os.read(fd, 1 << 20)
        if not b:
            return b"".join(chunks)
        chunks.append(b)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _die_with_parent() -> None:
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # (best effort: the closed pipe ends the child anyway)
        pass


def _child(scenario, job_fd: int, out_fd: int, kinds: tuple[str, ...], mask) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if signal.getsignal(signal.SIGHUP) not in (signal.SIG_IGN, None):  # (ignored under nohup: stays so)
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    _die_with_parent()
    from ..io import OutputSet

    OutputSet.in_place = True  # the parent has staged every file this process writes
    status = 0
    try:
        # what the drawing imports (contarm.viz imports matplotlib only when it draws), while
        # the parent plans
        from . import animate_result, plot_result, write_html  # noqa: F401

        if "plot" in kinds or "animate" in kinds:
            import matplotlib.backends.backend_agg  # noqa: F401
            import matplotlib.figure  # noqa: F401
            import mpl_toolkits.mplot3d  # noqa: F401
        if "html" in kinds:
            import plotly.graph_objects  # noqa: F401
        data = _read_all(job_fd)
        if not data:  # the parent ended before its plan was done (an error, Ctrl-C)
            os._exit(0)
        result, jobs = pickle.loads(data)
        draw_jobs(result, scenario, jobs)
        out = pickle.dumps(None)
    except BaseException as e:  # noqa: BLE001 - sent back to the parent, which reports it
        status = 1
        try:
            out = pickle.dumps(e)
            pickle.loads(out)
        except Exception:  # noqa: BLE001 - an exception that does not travel: its text does
            try:
                text = f"{type(e).__name__}: {e}"
            except Exception:  # noqa: BLE001 - (its str() fails too)
                text = type(e).__name__
            out = pickle.dumps(PictureError(text))
    _write_all(out_fd, out)
    os._exit(status)


class PictureWorker:
    """A forked process that will draw this run's pictures (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        The scenario the pictures are of (the child keeps the one it was forked with).
    kinds : tuple of str
        The pictures that may be asked for (among :data:`KINDS`): their modules are imported
        ahead.
    """

    def __init__(self, scenario, kinds: tuple[str, ...]) -> None:
        import signal
        import warnings

        job_r, job_w = os.pipe()
        out_r, out_w = os.pipe()
        for stream in (sys.stdout, sys.stderr):  # (None when the descriptor was closed)
            if stream is not None:
                stream.flush()
        # no SIGINT / SIGTERM between the fork and the child's own handlers (the parent's would
        # raise in the child); Python 3.12+ warns about forking beside native threads (above)
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM, signal.SIGHUP})
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                pid = os.fork()
        except BaseException:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            for fd in (job_r, job_w, out_r, out_w):
                os.close(fd)
            raise
        if pid == 0:  # the child: never returns into the caller
            try:
                os.close(job_w)
                os.close(out_r)
                _child(scenario, job_r, out_w, tuple(kinds), mask)
            finally:
                os._exit(1)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        os.close(job_r)
        os.close(out_w)
        self.pid, self._job, self._out = pid, job_w, out_r
        self.status: int | None = None  # the child's exit status, once reaped

    def draw(self, result, jobs: list[tuple[str, str, dict]]) -> None:
        """Draw ``jobs`` (``(kind, path, keyword arguments)``) of ``result``; raises the worker's
        exception if one failed.  Once only."""
        if self._job is None:
            raise RuntimeError("this picture worker has already drawn or been closed")
        try:
            try:
                _write_all(self._job, pickle.dumps((result, jobs)))
            except BrokenPipeError:  # the child died (killed): read what it left below
                pass
            os.close(self._job)
            self._job = None
            data = _read_all(self._out)
        except BaseException:  # an interrupt while it draws: it stops, before the staging's rollback
            self.close()
            raise
        self._reap(kill=False)
        self.close()
        if not data:
            how = f" (killed by signal {-self.status})" if self.status is not None and self.status < 0 else ""
            raise PictureError(f"the process drawing the pictures ended without an answer{how}")
        err = pickle.loads(data)
        if err is not None:
            raise err

    def _reap(self, kill: bool) -> None:
        if not self.pid:
            return
        if kill:
            import signal

            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            _, st = os.waitpid(self.pid, 0)
            self.status = os.waitstatus_to_exitcode(st)
        except ChildProcessError:
            pass
        self.pid = 0

    def close(self) -> None:
        """End the worker and reap it: a worker that has not answered is killed (it may be
        writing a staged file the caller is about to remove)."""
        self._reap(kill=True)
        for name in ("_job", "_out"):
            fd = getattr(self, name)
            if fd is not None:
                os.close(fd)
                setattr(self, name, None)


def picture_worker(scenario, kinds) -> PictureWorker | None:
    """A :class:`PictureWorker` for ``kinds`` (empty: None), or None where drawing stays in the
    caller's process (not Linux, no ``os.fork``, ``CONTARM_PICTURES=inline``)."""
    kinds = tuple(k for k in kinds if k in KINDS)
    if not kinds or not sys.platform.startswith("linux") or not hasattr(os, "fork"):
        return None
    if os.environ.get("CONTARM_PICTURES", "").strip().lower() == "inline":
        return None
    return PictureWorker(scenario, kinds)
