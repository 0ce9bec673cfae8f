"""Executors: worker counts, and a local Ray instance that never outlives its driver."""

import os
import signal
import subprocess
import sys
import time

import pytest

DRIVER = """
import sys, time
from gaitpredict.parallel.executors import RayExecutor

def neg(x):
    return -x

if __name__ == "__main__":
    ex = RayExecutor("", 2)
    assert ex.map(neg, [1, 2]) == [-1, -2]
    print("ready", flush=True)
    time.sleep(600)
"""


def _descendants(root: int) -> dict[int, bytes]:
    table = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", "rb") as f:
                    ppid = int(f.read().rsplit(b")", 1)[1].split()[1])
                with open(f"/proc/{d}/cmdline", "rb") as f:
                    table[int(d)] = (ppid, f.read())
            except (OSError, ValueError, IndexError):
                pass
    found, frontier = {}, {root}
    while frontier:
        frontier = {p for p, (pp, _) in table.items() if pp in frontier and p not in found}
        found.update({p: table[p][1] for p in frontier})
    return found


def _alive(procs: dict[int, bytes]) -> list[bytes]:
    left = []
    for pid, cmd in procs.items():
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if f.read() == cmd:
                    left.append(cmd[:60])
        except OSError:
            pass
    return left


@pytest.mark.slow
def test_sigkill_of_the_driver_leaves_no_ray_process(tmp_path):
    pytest.importorskip("ray")
    script = tmp_path / "driver.py"
    script.write_text(DRIVER)
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        time.sleep(2)  # the reaper has seen the agents
        procs = _descendants(p.pid)
        ray_procs = {k: v for k, v in procs.items() if b"ray" in v and b"-c" not in v.split(b"\0")[1:2]}
        assert len(ray_procs) >= 4, procs  # gcs, raylet, agents, workers
        p.send_signal(signal.SIGKILL)
        p.wait()
        deadline = time.time() + 30
        while _alive(ray_procs) and time.time() < deadline:
            time.sleep(0.5)
        assert not _alive(ray_procs), _alive(ray_procs)
        print(f"ray processes before SIGKILL of the driver: {len(ray_procs)}, after: 0")
    finally:
        if p.poll() is None:
            p.kill()


def test_pool_workers_default_to_the_cores():
    from gaitpredict.parallel.executors import local_workers

    assert local_workers(0) == os.cpu_count() and local_workers(1) == 1
