"""One job queue, one job at a time: each prediction runs in a child process (``serve.worker``)
that uses every core through its own process pool, so a second job waits its turn and the cores
are never oversubscribed. Cancel kills the child's process group; a killed or interrupted job
(the server stopped mid-run) resumes through the search's own resume.

Progress is read from the run directory (``generations.csv``, ``state.npz``, ``job.json``) about
twice a second and pushed to every page that listens (server-sent events), so two tabs show the
same job.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import subprocess
import sys
from collections import deque
from pathlib import Path

from gaitpredict.errors import GaitError
from gaitpredict.rundir import write_json
from gaitpredict.serve.store import Store, progress

POLL_S = 0.5


class Busy(GaitError):
    """The queue is full."""


class Jobs:
    """The queue (``max_waiting`` jobs may wait behind the running one)."""

    def __init__(self, store: Store, *, max_waiting: int = 4):
        self.store = store
        self.max_waiting = max_waiting
        self.waiting: deque[tuple[str, bool]] = deque()
        self.running: tuple[str, subprocess.Popen] | None = None
        self.listeners: set[asyncio.Queue] = set()
        self.last: dict[str, dict] = {}  # run id -> its latest event

    # requests --------------------------------------------------------------------------------
    def submit(self, run_id: str, *, resume: bool = False) -> int:
        """Queue a run; its place in the queue (0: it starts now). ``Busy`` when the queue is full."""
        if self.active(run_id):
            raise GaitError(f"run {run_id}: already queued or running")
        if len(self.waiting) >= self.max_waiting:
            raise Busy(f"{len(self.waiting)} predictions are waiting already; try again when one has finished")
        self.waiting.append((run_id, resume))
        self._event(run_id, state="queued", place=len(self.waiting) - (0 if self.running else 1))
        return len(self.waiting) - (0 if self.running else 1)

    def active(self, run_id: str) -> bool:
        return (self.running is not None and self.running[0] == run_id) or any(r == run_id for r, _ in self.waiting)

    def cancel(self, run_id: str) -> None:
        """Stop a run (running: its processes are killed; waiting: taken off the queue)."""
        spec = self.store.spec(run_id)
        self.store.write_spec(run_id, spec | {"cancelled": True})
        if self.running is not None and self.running[0] == run_id:
            self._kill(self.running[1])
        elif any(r == run_id for r, _ in self.waiting):
            self.waiting = deque(item for item in self.waiting if item[0] != run_id)
        else:
            raise GaitError(f"run {run_id}: neither running nor waiting")
        self._event(run_id, state="cancelled")

    def recover(self) -> list[str]:
        """Queue every run of the app that was neither finished, failed nor cancelled (the server
        stopped while it ran or waited); they resume."""
        again = []
        for run in sorted(self.store.runs(), key=lambda r: r["created"]):
            if run["state"] in ("queued", "running", "unknown") and (self.store.root / run["id"] / "serve.json").is_file():
                with contextlib.suppress(GaitError):
                    self.submit(run["id"], resume=True)
                    again.append(run["id"])
        return again

    # the loop --------------------------------------------------------------------------------
    async def loop(self) -> None:
        """Start waiting jobs, read progress, notice the end of each."""
        while True:
            try:
                self.step()
            except Exception as exc:  # a damaged run never stops the queue: it fails alone
                if self.running is not None:
                    self._kill(self.running[1])
                    self._event(self.running[0], state="failed", error=f"{type(exc).__name__}: {exc}")
                    self.running = None
            await asyncio.sleep(POLL_S)

    def step(self) -> None:
        if self.running is None and self.waiting:
            run_id, resume = self.waiting.popleft()
            self.running = (run_id, self._start(run_id, resume))
            self._event(run_id, state="running", stage="starting")
        if self.running is None:
            return
        run_id, proc = self.running
        d = self.store.run_dir(run_id, exists=False)
        event = {"state": "running", **progress(d)}
        job = _read(d / "job.json")
        if job.get("stage"):
            event["stage"] = job["stage"]
        code = proc.poll()
        if code is not None:
            self.running = None
            summary = self.store.summary(run_id)
            if summary["state"] not in ("finished", "failed", "cancelled"):  # killed from outside: say so in the run
                error = f"the job's process ended with code {code} at stage {job.get('stage', 'start')}"
                write_json(d / "job.json", {"state": "failed", "stage": job.get("stage"), "error": error})
                summary = self.store.summary(run_id)
            event.update(state=summary["state"] if summary["state"] in ("finished", "failed", "cancelled") else "failed",
                         error=summary["error"] or (None if code == 0 else f"the job's process ended with code {code}"),
                         objective=summary["objective"])
        self._event(run_id, **event)

    def _start(self, run_id: str, resume: bool) -> subprocess.Popen:
        d = self.store.run_dir(run_id)
        with contextlib.suppress(FileNotFoundError):
            (d / "job.json").unlink()
        log = open(d / "job.log", "ab")
        try:
            return subprocess.Popen([sys.executable, "-m", "gaitpredict.serve.worker", str(d)] + (["--resume"] if resume else []),
                                    stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                                    env=os.environ | {"PYTHONUNBUFFERED": "1"})
        finally:
            log.close()

    @staticmethod
    def _kill(proc: subprocess.Popen) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)  # the pool's workers too
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=10)

    def shutdown(self) -> None:
        """Stop the running job's processes (it resumes when the server starts again)."""
        if self.running is not None:
            self._kill(self.running[1])
            self.running = None

    # events ----------------------------------------------------------------------------------
    def _event(self, run_id: str, **fields) -> None:
        event = {"run": run_id, **fields}
        if self.last.get(run_id) == event:
            return
        self.last[run_id] = event
        for q in list(self.listeners):
            with contextlib.suppress(asyncio.QueueFull):
                q.put_nowait(event)

    def snapshot(self) -> list[dict]:
        """The latest event of every job this server has seen, the active ones last."""
        return sorted(self.last.values(), key=lambda e: self.active(e["run"]))

    def listen(self) -> asyncio.Queue:
        q: asyncio.Queue = asyncio.Queue(maxsize=1000)
        self.listeners.add(q)
        return q


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
