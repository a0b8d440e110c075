"""Shared fixtures: ``xcell-sitl`` as a real subprocess, always stopped at teardown.

``start_sitl`` (per test) and ``start_module_sitl`` (per module) are factories::

    run = start_sitl("--seed", "3", speedup=0)      # starts xcell-sitl, waits until its ports are bound
    client = LockstepClient(run.instance)
    ...
    summary = run.stop()                      # 'stop' on the control port; the JSON summary
    header, records = load_truth(run.truth_path)

Each SITL gets a free instance number from 20..60 from the public harness' allocator
(:func:`autopilot.harness.launch.free_instances`: its ports checked free and the number
reserved against parallel runs; a SITL that still fails to bind is restarted on the next
number), so the tests never meet a developer's SITL on 0..9 nor each other. The processes are
started with :func:`autopilot.harness.launch.start_child` (they die with the test run, even a
killed one). Logs go to a temporary directory, the working directory is temporary too
(nothing lands in the repo). At teardown every SITL still running is asked to stop, then
terminated, then killed.
"""

from __future__ import annotations

import itertools
import json
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from autopilot.harness.children import DrainedChild, console_script
from autopilot.harness.launch import control_port, free_instances, hil_port, release_instance
from autopilot.harness.sitl_control import control_command, control_status

INSTANCE_RANGE = range(20, 61)


def sitl_command() -> list[str]:
    """The ``xcell-sitl`` console script of this interpreter's environment."""
    return console_script("xcell-sitl", "sitl.cli.sitl")


def free_instance(exclude: tuple[int, ...] = ()) -> int:
    """An instance number in 20..60 whose ports are free, reserved until :func:`release_instance`."""
    return free_instances(1, start=INSTANCE_RANGE.start, stop=INSTANCE_RANGE.stop - 1, exclude=exclude)[0]


class SitlRun:
    """One ``xcell-sitl`` subprocess (a :class:`~autopilot.harness.children.DrainedChild`)."""

    READY = "X-Cell SITL instance"

    def __init__(self, instance: int, args: list[str], log_dir: Path, cwd: Path) -> None:
        self.instance = instance
        self.hil_port = hil_port(instance)
        self.control_port = control_port(instance)
        self.log_dir = log_dir
        # the SITL tests check the physics step by step: the truth log at every step unless asked
        full = [] if any(a.startswith("--truth-log") for a in args) else ["--truth-log-full"]
        self.argv = [*sitl_command(), "--instance", str(instance), "--log-dir", str(log_dir), *full, *args]
        self.child = DrainedChild(self.argv, cwd=cwd)
        self.proc = self.child.proc
        self.stdout_lines = self.child.stdout
        self.stderr_lines = self.child.stderr
        self.summary: dict | None = None

    # --- waiting ------------------------------------------------------------------------------
    def wait_stderr(self, text: str, timeout_s: float = 10.0, start: int = 0) -> str:
        """The first stderr line (from line index ``start``) containing ``text``."""
        line = self.child.wait_stderr(text, timeout_s, start)
        if line is None:
            raise TimeoutError(f"no stderr line with {text!r}; stderr so far:\n{self.stderr_text}")
        return line

    def wait_ready(self, timeout_s: float = 30.0) -> bool:
        """True once the SITL has bound its ports; False if it exited before."""
        try:
            self.wait_stderr(self.READY, timeout_s)
            return True
        except TimeoutError:
            if self.proc.poll() is not None:
                return False
            raise

    @property
    def stderr_text(self) -> str:
        return self.child.stderr_text

    @property
    def stdout_text(self) -> str:
        return self.child.stdout_text

    # --- control socket -----------------------------------------------------------------------
    def command(self, text: str, timeout_s: float = 3.0) -> str:
        return control_command(self.instance, text, timeout_s)

    def status(self, timeout_s: float = 3.0) -> dict:
        return control_status(self.instance, timeout_s)

    def wait_exit(self, timeout_s: float = 15.0) -> int:
        rc = self.child.wait_exit(timeout_s)
        if rc is None:
            raise subprocess.TimeoutExpired(self.argv, timeout_s)
        return rc

    def stop(self, timeout_s: float = 15.0) -> dict:
        """Send ``stop``, wait for the exit, return the JSON summary line of stdout."""
        if self.proc.poll() is None:
            self.command("stop")
        rc = self.wait_exit(timeout_s)
        release_instance(self.instance)
        assert rc == 0, f"xcell-sitl exited with {rc}:\n{self.stderr_text}"
        self.summary = json.loads(self.stdout_lines[-1])
        return self.summary

    @property
    def truth_path(self) -> str:
        if self.summary is not None and self.summary.get("truth_log"):
            return self.summary["truth_log"]
        logs = sorted(self.log_dir.glob(f"sitl-{self.instance}-*.truth"))
        assert len(logs) == 1, logs
        return str(logs[0])

    def kill(self) -> None:
        """Stop the process whatever state it is in (stop command, SIGTERM, SIGKILL)."""
        stopping = False
        if self.proc.poll() is None:
            try:
                self.command("stop", timeout_s=1.0)
                stopping = True
            except (TimeoutError, OSError):
                pass
        self.child.kill(grace_s=3.0 if stopping else 0.0, term_s=3.0)
        release_instance(self.instance)


def _factory(tmp_dir: Path):
    runs: list[SitlRun] = []
    counter = itertools.count()

    def start(*args: str, speedup: float = 0.0, seed: int = 0, log_dir: Path | None = None,
              attempts: int = 5) -> SitlRun:
        """Start ``xcell-sitl --speedup S --seed K ARGS...`` on a free instance; wait until ready."""
        k = next(counter)
        logs = Path(log_dir) if log_dir is not None else tmp_dir / f"sitl-logs-{k}"
        logs.mkdir(parents=True, exist_ok=True)
        failed: list[int] = []  # numbers another process bound meanwhile
        for _ in range(attempts):
            run = SitlRun(free_instance(tuple(failed)), ["--speedup", f"{speedup:g}", "--seed", str(seed), *args],
                          logs, tmp_dir)
            runs.append(run)
            if run.wait_ready():
                return run
            run.kill()
            failed.append(run.instance)
            if "cannot bind" not in run.stderr_text:
                raise RuntimeError(f"xcell-sitl did not start ({run.proc.returncode}):\n{run.stderr_text}")
        raise RuntimeError("xcell-sitl could not bind a free instance")

    def cleanup() -> None:
        for run in runs:
            run.kill()
        alive = [r.proc.pid for r in runs if r.proc.poll() is None]
        assert not alive, f"SITL processes left running: {alive}"

    return start, cleanup


@pytest.fixture
def start_sitl(tmp_path):
    """Factory of ``xcell-sitl`` subprocesses that live for one test (see module docstring)."""
    start, cleanup = _factory(tmp_path)
    yield start
    cleanup()


@pytest.fixture(scope="module")
def start_module_sitl(tmp_path_factory):
    """Like ``start_sitl``, for module-scoped fixtures (the processes live until the module ends)."""
    start, cleanup = _factory(tmp_path_factory.mktemp("sitl"))
    yield start
    cleanup()



@pytest.fixture(scope="session")
def run_sitl_cli_many():
    """Run ``xcell-sitl --instance N ARGS...`` to completion for several argument lists at
    once (each on a free instance; ARGS may override it); returns name -> CompletedProcess
    (returncode None if it had to be killed after ``timeout_s``)."""

    def run(cases: dict[str, list[str]], cwd: Path, timeout_s: float = 30.0,
            parallel: int = 4) -> dict[str, subprocess.CompletedProcess]:
        def one(args: list[str]) -> subprocess.CompletedProcess:
            n = free_instance()
            argv = [*sitl_command(), "--instance", str(n), *args]
            try:
                return subprocess.run(argv, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                      timeout=timeout_s, cwd=cwd)
            except subprocess.TimeoutExpired as exc:  # subprocess.run has killed it
                return subprocess.CompletedProcess(argv, None, exc.stdout or "", exc.stderr or "")
            finally:
                release_instance(n)

        with ThreadPoolExecutor(parallel) as pool:
            futures = {name: pool.submit(one, args) for name, args in cases.items()}
            return {name: f.result() for name, f in futures.items()}

    return run


@pytest.fixture(scope="session")
def head_on_runs(tmp_path_factory):
    """The 2-vehicle head-on swap (``tests.fleet_run.HEAD_ON_MISSION``, UDP, seed 7) flown by two
    fleets AT ONCE: lockstep (``--speedup 0``) and paced at real time (``--speedup 1``);
    ``{0.0: (rc, output, summary, dir), 1.0: ...}``. One pair of runs serves the head-on test
    (tests/test_fleet_scenarios.py) and the same-summary-at-any-speed-up test
    (tests/test_fleet_behaviour.py); the paced run mostly waits, so beside the lockstep run it
    costs little more than its own sim time of wall time."""
    from tests.fleet_run import HEAD_ON_MISSION, run_fleets

    root = tmp_path_factory.mktemp("head_on")
    mission = root / "head_on.toml"
    mission.write_text(HEAD_ON_MISSION)
    dirs = {s: root / f"s{s:g}" for s in (0.0, 1.0)}
    got = run_fleets({s: {"mission": mission, "tmp_path": d, "transport": "udp", "count": 2, "speedup": s,
                          "seed": 7, "extra": ["--max-mission-s", "120"]} for s, d in dirs.items()})
    return {s: (*got[s], dirs[s]) for s in dirs}


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False,
                     help="also run the tests marked slow (soak runs, full scenario grids); "
                          "XCELL_RUNSLOW=1 does the same")


def pytest_collection_modifyitems(config, items):
    import os

    if config.getoption("--runslow") or os.environ.get("XCELL_RUNSLOW") == "1":
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow (or XCELL_RUNSLOW=1)")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
