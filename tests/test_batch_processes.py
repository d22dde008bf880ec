"""cfmest batch's processes (issue 20 "Processes", issue 22 Ctrl-C), through the real command line:

* SIGKILL of the main ``cfmest batch -j 2`` process leaves no process behind (its session, scanned in
  /proc: every worker died with it);
* a worker killed while it computes a trial: that trial is run again alone and the batch completes; a
  trial whose worker dies twice fails by itself, every other trial is done, ``trials.csv`` is written;
* SIGINT (Ctrl-C): exit 130, nothing more starts, ``trials.csv`` written with the trials that finished
  (``done``) and the others (``cancelled``).

Trials are the corpus's tiny biped on a slowed-down copy of ``valid.mot`` (cheap, no shared data needed).
Linux only (/proc).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cfmest.app.batch import RECORD, WORK, read_manifest, read_table, trial_key

CORPUS = Path(__file__).parent / "corpus"
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="scans /proc (Linux)")


def _stat(pid: int):
    """``(state, ppid, session id)`` of a process from /proc, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    rest = text[text.rindex(")") + 2:].split()
    return rest[0], int(rest[1]), int(rest[3])


def _session(sid: int) -> list[int]:
    """Live (not zombie) processes of the session ``sid``."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            st = _stat(int(d))
            if st is not None and st[2] == sid and st[0] != "Z":
                out.append(int(d))
    return out


def _children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            st = _stat(int(d))
            if st is not None and st[1] == pid and st[0] != "Z":
                out.append(int(d))
    return out


def _workers(pid: int) -> list[int]:
    """The pool workers among a process's children (spawned: ``python -c 'from multiprocessing.spawn ...'``)."""
    out = []
    for c in _children(pid):
        try:
            cmd = Path(f"/proc/{c}/cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"spawn_main" in cmd:
            out.append(c)
    return out


def _wait(cond, timeout: float, every: float = 0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(every)
    return cond()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The tiny biped and a 10 s motion (``valid.mot`` slowed down 25 times)."""
    from cfmest.osim.storage import Table, read_storage, write_storage

    d = tmp_path_factory.mktemp("inputs")
    (d / "tiny_biped.osim").write_bytes((CORPUS / "tiny_biped.osim").read_bytes())
    m = read_storage(CORPUS / "valid.mot")
    t = np.arange(1000) * 0.01
    data = np.column_stack([np.interp(t / 25, m.time, m.data[:, k]) for k in range(m.data.shape[1])])
    write_storage(d / "slow.mot", Table(time=t, columns=m.columns, data=data, name="slow", in_degrees=True))
    return d


def _manifest(inputs: Path, folder: Path, n: int) -> Path:
    lines = ["model,motion,name"] + [f"{inputs / 'tiny_biped.osim'},{inputs / 'slow.mot'},t{i}" for i in range(n)]
    p = folder / "manifest.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def _start(manifest: Path, out: Path, jobs: int = 2):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "cfmest.app.cli", "-q", "batch", str(manifest), "-o", str(out),
                             "-j", str(jobs), "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)


def _finish(p, timeout: float = 240):
    try:
        _, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise
    return p.returncode, err


def test_sigkill_of_the_main_process_leaves_no_process_behind(inputs, tmp_path):
    out = tmp_path / "out"
    p = _start(_manifest(inputs, tmp_path, 40), out)
    try:  # both workers up and computing trials
        workers = _wait(lambda: list(out.glob(f"t*/{RECORD}")) and len(_workers(p.pid)) == 2 and _workers(p.pid),
                        timeout=180)
        assert workers and len(workers) == 2, "the batch never had its two workers"
        assert p.poll() is None
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        left = _wait(lambda: not _session(p.pid), timeout=20)
        stray = _session(p.pid)
        assert left and not stray, f"processes left behind after SIGKILL of the batch: {stray}"
        assert all(_stat(w) is None or _stat(w)[0] == "Z" for w in workers)
        print(f"SIGKILL of the batch with workers {workers}: {len(stray)} processes left")
    finally:
        for pid in _session(p.pid):
            os.kill(pid, signal.SIGKILL)
        p.communicate()


def _killer(out: Path, keys: dict, times: dict, killed: list, stop: threading.Event):
    """Kill the worker of each trial in ``times`` (name → how many times) whenever it starts computing it
    (its staging folder ``<key16>.<worker pid>.*`` appears)."""
    seen = set()
    tmp = out / WORK / "tmp"
    while not stop.is_set():
        try:
            names = os.listdir(tmp)
        except OSError:
            names = []
        for n in names:
            if n in seen:
                continue
            seen.add(n)
            parts = n.split(".")
            for name, k in keys.items():
                if parts[0] == k[:16] and times.get(name, 0) > 0:
                    times[name] -= 1
                    try:
                        os.kill(int(parts[1]), signal.SIGKILL)
                        killed.append((name, int(parts[1])))
                    except (ProcessLookupError, ValueError):
                        pass
        time.sleep(0.005)


def test_a_killed_worker_fails_only_its_own_trial(inputs, tmp_path):
    manifest = _manifest(inputs, tmp_path, 6)
    keys = {t.name: trial_key(t) for t in read_manifest(manifest, {"no_plots": True})}
    out = tmp_path / "out"
    killed: list = []
    stop = threading.Event()
    times = {"t1": 1, "t3": 2}  # t1: killed once (retried alone, done); t3: killed twice (fails)
    watch = threading.Thread(target=_killer, args=(out, keys, times, killed, stop), daemon=True)
    watch.start()
    p = _start(manifest, out)
    try:
        rc, err = _finish(p)
    finally:
        stop.set()
        watch.join()
    assert {n for n, _ in killed} == {"t1", "t3"}, killed
    rows = {r["name"]: r for r in read_table(out / "trials.csv")}
    assert list(rows) == [f"t{i}" for i in range(6)]
    assert rc == 1, err  # a trial failed; no "internal error", no BrokenProcessPool
    assert "internal error" not in err and "BrokenProcessPool" not in err
    assert rows["t3"]["status"] == "failed" and "worker process died" in rows["t3"]["error"]
    for name, r in rows.items():
        if name != "t3":
            assert r["status"] == "done", (name, r["error"])
            assert (out / name / RECORD).is_file() and list((out / name).glob("*_cfm.mot"))
    assert not (out / "t3").exists() or not list((out / "t3").glob("*_cfm.mot"))
    assert not list((out / WORK / "tmp").glob("*")) if (out / WORK / "tmp").exists() else True
    assert not _session(p.pid)


def test_sigint_exits_130_and_writes_the_table(inputs, tmp_path):
    out = tmp_path / "out"
    p = _start(_manifest(inputs, tmp_path, 30), out)
    try:
        first = _wait(lambda: list(out.glob(f"t*/{RECORD}")), timeout=180)
        assert first, "no trial finished"
        os.kill(p.pid, signal.SIGINT)
        rc, err = _finish(p, timeout=120)
    finally:
        for pid in _session(p.pid):
            os.kill(pid, signal.SIGKILL)
    assert rc == 130, err
    rows = read_table(out / "trials.csv")
    assert [r["name"] for r in rows] == [f"t{i}" for i in range(30)]
    status = [r["status"] for r in rows]
    assert set(status) <= {"done", "cancelled"} and status.count("done") >= 1
    assert status.count("cancelled") >= 20  # the trials not started were not run (at most 2 were running)
    for r in rows:
        published = (out / r["name"] / RECORD).is_file()
        assert published == (r["status"] == "done"), r["name"]  # done ⇔ published whole
    assert not list((out / WORK / "tmp").glob("*")) if (out / WORK / "tmp").exists() else True
    assert not _session(p.pid)
