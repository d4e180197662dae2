"""``gaitplan batch --scheduler``: batch planning on a real Dask cluster on 127.0.0.1.

One ``dask scheduler`` and one steady ``dask worker`` (with its nanny, which
restarts a worker process that dies) run for the module; some tests add a
second worker whose every plan hangs (the test-only hook in
``tests/batch_hooks/sitecustomize.py``), to have a task caught running when
that worker is killed or the client gets Ctrl-C. The scheduler allows one
worker death per task (``allowed-failures`` 1; the default is 3). Problems are
tiny: HyQ, flat floor, 4 footsteps, 0.2 m.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

distributed = pytest.importorskip("distributed")

from planner.cli import main  # noqa: E402
from planner.plan import load_plan  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FLAT = ROOT / "terrains" / "flat.json"
HOOKS = Path(__file__).resolve().parent / "batch_hooks"
BIN = Path(sys.executable).parent


def write_terrain(folder: Path, stem: str, goal_x: float = 0.2, name: str | None = None) -> Path:
    data = json.loads(FLAT.read_text())
    data["task"]["goal"]["xy"] = [goal_x, 0.0]
    if name is not None:
        data["name"] = name
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.json"
    path.write_text(json.dumps(data, indent=1))
    return path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def dask_env(**extra: str) -> dict[str, str]:
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1", "PYTHONUNBUFFERED": "1"}
    env.update(extra)
    return env


class Cluster:
    """A scheduler and its workers, each in its own process group (killed as a whole at the end)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.address = f"tcp://127.0.0.1:{free_port()}"
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.client: Any = None

    def _spawn(self, name: str, argv: list[str], env: dict[str, str]) -> None:
        log = open(self.folder / f"{name}.log", "ab")  # noqa: SIM115 (the child holds it)
        self.procs[name] = subprocess.Popen(argv, cwd=self.folder, env=env, stdout=log, stderr=log,
                                            start_new_session=True)
        log.close()

    def start(self) -> Cluster:
        port = self.address.rsplit(":", 1)[1]
        self._spawn("scheduler", [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", port,
                                  "--no-dashboard"], dask_env())
        self.add_worker("steady", crash="crash_segv:segv")
        self.client = distributed.Client(self.address, timeout=60, set_as_default=False)
        self.wait_for("steady")
        return self

    def add_worker(self, name: str, crash: str) -> None:
        env = dask_env(PYTHONPATH=os.pathsep.join([str(HOOKS), os.environ.get("PYTHONPATH", "")]),
                       GAITPLAN_TEST_CRASH=crash)
        self._spawn(name, [str(BIN / "dask"), "worker", self.address, "--nthreads", "1", "--name", name,
                           "--host", "127.0.0.1", "--no-dashboard"], env)

    def workers(self) -> dict[str, str]:
        """Worker name -> address, as the scheduler knows them now."""
        info = self.client.scheduler_info()["workers"]
        return {str(w["name"]): addr for addr, w in info.items()}

    def wait_for(self, name: str, timeout_s: float = 90.0) -> str:
        deadline = time.monotonic() + timeout_s
        while name not in self.workers():
            if time.monotonic() > deadline:
                raise AssertionError(f"worker {name} did not join:\n{self.log(name)}")
            time.sleep(0.2)
        return self.workers()[name]

    def kill(self, name: str) -> None:
        proc = self.procs.pop(name)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(20)

    def log(self, name: str) -> str:
        path = self.folder / f"{name}.log"
        return path.read_text(errors="replace")[-3000:] if path.exists() else ""

    def stop(self) -> None:
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close(timeout=5)
        for name in list(self.procs):
            self.kill(name)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    c = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        yield c.start()
    finally:
        c.stop()


def batch(args: list[str], **popen: Any) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "planner.cli", "batch", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=dask_env(), **popen)


def rows(out: Path) -> dict[str, dict[str, str]]:
    with open(out / "summary.csv", newline="") as fh:
        return {Path(r["file"]).stem: r for r in csv.DictReader(fh)}


def wait_running(cluster: Cluster, address: str, timeout_s: float = 90.0) -> None:
    """Until the worker at ``address`` is running a task."""
    deadline = time.monotonic() + timeout_s
    while not cluster.client.processing().get(address):
        if time.monotonic() > deadline:
            raise AssertionError(f"no task reached {address}")
        time.sleep(0.1)


def test_batch_on_the_cluster_writes_plans_and_summary_and_resumes(cluster: Cluster, tmp_path: Path) -> None:
    for stem in ("a", "b"):
        write_terrain(tmp_path / "in", stem)
    write_terrain(tmp_path / "in", "off", goal_x=5.0)  # goal beyond the floor: infeasible
    out = tmp_path / "out"
    steady = cluster.workers()["steady"]
    args = [str(tmp_path / "in"), "-o", str(out), "--scheduler", cluster.address, "--footsteps", "4"]
    p = batch(args)
    stdout, stderr = p.communicate(timeout=180)
    assert p.returncode == 1, stderr  # "off" has no plan
    assert f"of the Dask cluster at {cluster.address}" in stdout
    assert "a task whose worker dies is run again up to 1 time(s)" in stderr
    table = rows(out)
    assert {s: r["status"] for s, r in table.items()} == {"a": "optimal", "b": "optimal", "off": "infeasible"}
    for stem in ("a", "b", "off"):
        assert table[stem]["worker"] == steady, table[stem]
        plan = load_plan(out / table[stem]["plan"])  # written by the client, from the plan the worker sent
        assert plan.status == table[stem]["status"] and len(plan.stats["input_sha256"]) == 64
    assert table["a"]["verified"] == "true" and table["a"]["reason"] == ""
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["options"]["scheduler"] == cluster.address
    assert summary["options"]["allowed_failures"] == 1 and summary["jobs"] == 1

    p = batch([*args, "-q"])  # the same command again: everything is kept, nothing runs on the cluster
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 1, stderr
    again = json.loads((out / "summary.json").read_text())
    assert again["counts"]["reused"] == 3 and again["counts"]["planned"] == 0, again["counts"]
    assert all(r["worker"] == "" for r in rows(out).values())


def test_a_killed_worker_loses_only_its_task_which_runs_again(cluster: Cluster, tmp_path: Path) -> None:
    cluster.add_worker("doomed", crash="*:hang")  # every plan there hangs until the worker is killed
    doomed = cluster.wait_for("doomed")
    steady = cluster.workers()["steady"]
    for stem in ("c", "d", "e"):
        write_terrain(tmp_path / "in", stem)
    out = tmp_path / "out"
    p = batch([str(tmp_path / "in"), "-o", str(out), "--scheduler", cluster.address, "--footsteps", "4"])
    try:
        wait_running(cluster, doomed)
        cluster.kill("doomed")  # with its nanny: gone for good
        stdout, stderr = p.communicate(timeout=180)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stdout + stderr
    table = rows(out)
    assert {s: (r["status"], r["verified"]) for s, r in table.items()} == {s: ("optimal", "true") for s in "cde"}
    assert {r["worker"] for r in table.values()} == {steady}
    rerun = [s for s, r in table.items() if "after 1 worker(s) it was given to died" in r["reason"]]
    assert len(rerun) == 1, {s: r["reason"] for s, r in table.items()}
    assert f"planned on {steady}" in table[rerun[0]]["reason"]
    assert "it was given to died" in (out / "batch.log").read_text()


def test_ctrl_c_cancels_the_batch_on_the_cluster_and_the_same_command_resumes(cluster: Cluster,
                                                                              tmp_path: Path) -> None:
    cluster.add_worker("stuck", crash="*:hang")
    stuck = cluster.wait_for("stuck")
    for stem in ("f", "g"):
        write_terrain(tmp_path / "in", stem)
    out = tmp_path / "out"
    args = [str(tmp_path / "in"), "-o", str(out), "--scheduler", cluster.address, "--footsteps", "4"]
    p = batch(args, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        wait_running(cluster, stuck)
        deadline = time.monotonic() + 120  # the other terrain is planned by the steady worker
        while not (out / "summary.csv").exists() or not any(r["status"] for r in rows(out).values()):
            assert time.monotonic() < deadline and p.poll() is None, p.communicate()
            time.sleep(0.2)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, stdout + stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["complete"] and summary["interrupted"]
    assert summary["counts"]["done"] == 1 and len(summary["pending"]) == 1, summary
    deadline = time.monotonic() + 30  # the cancel reached the scheduler: nothing of ours is left there
    while any(cluster.client.processing().values()):
        assert time.monotonic() < deadline, cluster.client.processing()
        time.sleep(0.2)
    cluster.kill("stuck")

    p = batch([*args, "-q"])  # resume: the plan received is kept, the pending terrain is planned
    stdout, stderr = p.communicate(timeout=180)
    assert p.returncode == 0, stdout + stderr
    resumed = json.loads((out / "summary.json").read_text())
    assert resumed["complete"] and resumed["counts"]["reused"] == 1 and resumed["counts"]["planned"] == 1


def test_a_terrain_that_kills_every_worker_fails_after_the_allowed_retries(cluster: Cluster,
                                                                           tmp_path: Path) -> None:
    write_terrain(tmp_path / "in", "crash_segv", name="crash_segv")  # segfaults the worker that plans it
    write_terrain(tmp_path / "in", "h")
    out = tmp_path / "out"
    p = batch([str(tmp_path / "in"), "-o", str(out), "--scheduler", cluster.address, "--footsteps", "4", "-q"])
    stdout, stderr = p.communicate(timeout=240)
    assert p.returncode == 1, stdout + stderr
    table = rows(out)
    assert table["h"]["status"] == "optimal" and table["h"]["verified"] == "true"
    crash = table["crash_segv"]
    assert crash["status"] == "failed" and crash["plan"] == ""
    assert "2 Dask workers died while planning" in crash["reason"], crash
    assert "allowed-failures is 1" in crash["reason"]
    assert crash["worker"].startswith("tcp://127.0.0.1:")
    assert not list(out.glob("crash_segv_*.json"))
    assert "crash_segv" in stdout  # the reason is printed for every terrain without a plan


def test_bad_scheduler_arguments_are_one_line_errors(tmp_path: Path) -> None:
    import dask

    write_terrain(tmp_path / "in", "a")
    base = [str(tmp_path / "in"), "-o", str(tmp_path / "out")]
    port = free_port()  # nothing listens there
    cases = [
        (["--scheduler", "localhost:8786"], "--scheduler: neither a scheduler address (tcp://HOST:PORT)"),
        (["--scheduler", "http://127.0.0.1:8786"], "--scheduler: unsupported protocol"),
        (["--scheduler", "tcp://127.0.0.1:99999"], "--scheduler: expected tcp://HOST:PORT"),
        (["--scheduler", f"tcp://127.0.0.1:{port}", "--jobs", "2"], "--jobs: sets local worker processes"),
        (["--scheduler", f"tcp://127.0.0.1:{port}", "--robot", str(ROOT / "x.toml")],
         "a batch on a Dask cluster plans bundled robots only"),
        (["--scheduler", f"tcp://127.0.0.1:{port}"], "cannot connect to the Dask scheduler"),
    ]
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        for extra, message in cases:
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                code = main(["batch", *base, *extra])
            lines = err.getvalue().strip().splitlines()
            assert code == 2, (extra, err.getvalue())
            assert len(lines) == 1 and lines[0].startswith("gaitplan: error: ") and message in lines[0], lines
