"""pytest plugin of the X-Cell SITL (installed with the package; entry point ``pytest11: xcell``).

Fixtures
--------
``xcell_vehicle``
    One simulated X-Cell (``xcell-vehicle``: SITL + autopilot), lockstep, on a free instance,
    started and connected before the test and stopped after it: an
    :class:`autopilot.harness.vehicle.SimVehicle` with ``.mavlink`` (the connected pymavlink
    ``mavutil`` connection), ``.instance``, ``.sysid``, ``.sim_s``, ``.wait_sim(seconds)``,
    ``.truth()`` (the truth log so far, as ``sitl.truthlog.load_truth`` returns it), and the
    link helpers ``set_mode``, ``arm``, ``takeoff``, ``land``, ``wait_until``, ``command``,
    ``upload_mission``... Options per test with the marker
    ``@pytest.mark.xcell_vehicle(seed=3, scenario="wind.toml", scenario_text=..., home=..., speedup=...)``.
``xcell_fleet``
    A :class:`~autopilot.harness.vehicle.Fleet` of N vehicles (default 2): N from
    ``@pytest.mark.xcell_fleet(n=3, ...)`` or from indirect parametrisation,
    ``@pytest.mark.parametrize("xcell_fleet", [2, 3], indirect=True)`` (an int, or a dict of
    :meth:`Fleet.start <autopilot.harness.vehicle.Fleet.start>` arguments with ``n``).

Options
-------
``--xcell-speedup S``   sim/wall pacing of the vehicles (default 0: lockstep, as fast as possible)
``--xcell-keep-logs``   keep every run's logs (default: only those of failing tests)
``--xcell-log-dir DIR`` put the runs' logs under DIR (default: pytest's tmp_path)

When a test that used a vehicle fails, its report gets a section "xcell logs" with the paths
of the truth log(s), the ``.tlog`` files and the vehicle's stderr.
"""

from __future__ import annotations

import os
import re
import shutil
from typing import Any

import pytest

_KEY = "_xcell_runs"


def pytest_addoption(parser: Any) -> None:
    g = parser.getgroup("xcell", "X-Cell SITL vehicles")
    g.addoption("--xcell-speedup", type=float, default=0.0, metavar="S",
                help="sim/wall pacing of xcell_vehicle / xcell_fleet (0 = lockstep as fast as possible)")
    g.addoption("--xcell-keep-logs", action="store_true", default=False,
                help="keep the logs of passing tests too (default: only of failing ones)")
    g.addoption("--xcell-log-dir", default=None, metavar="DIR",
                help="directory for the vehicles' logs (default: pytest's tmp_path)")


def pytest_configure(config: Any) -> None:
    config.addinivalue_line("markers", "xcell_vehicle(**kw): options of the xcell_vehicle fixture "
                            "(seed, scenario, scenario_text, home, speedup, autopilot_args, sitl_args)")
    config.addinivalue_line("markers", "xcell_fleet(n=2, **kw): size and options of the xcell_fleet fixture")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: Any, call: Any):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, f"_xcell_rep_{rep.when}", rep)
    runs = getattr(item, _KEY, None)
    if rep.failed and runs:
        lines = []
        for v in runs:
            p = v.process
            lines.append(f"vehicle instance {p.instance} (sysid {p.sysid}):")
            lines.append(f"  truth log: {p.truth_path()}")
            for t in p.tlog_paths():
                lines.append(f"  tlog:      {t}")
            lines.append(f"  stderr:    {p.stderr_path}")
        rep.sections.append(("xcell logs", "\n".join(lines)))


def _run_dir(request: Any, tmp_path_factory: Any) -> str:
    base = request.config.getoption("--xcell-log-dir")
    name = re.sub(r"[^\w.-]+", "_", request.node.name)[:60]
    if base:
        os.makedirs(base, exist_ok=True)
        d = os.path.join(os.path.abspath(base), name)
        k = 1
        while os.path.exists(d):
            k += 1
            d = os.path.join(os.path.abspath(base), f"{name}-{k}")
        os.makedirs(d)
        return d
    return str(tmp_path_factory.mktemp(f"xcell-{name}", numbered=True))


def _marker_kwargs(request: Any, name: str) -> dict:
    m = request.node.get_closest_marker(name)
    kw = dict(m.kwargs) if m is not None else {}
    if m is not None and m.args:
        kw.setdefault("n", m.args[0])
    return kw


def _finish(request: Any, run_dir: str) -> None:
    """Remove the logs of a passing test unless --xcell-keep-logs or --xcell-log-dir."""
    failed = any(getattr(getattr(request.node, f"_xcell_rep_{w}", None), "failed", False)
                 for w in ("setup", "call"))
    cfg = request.config
    if not failed and not cfg.getoption("--xcell-keep-logs") and not cfg.getoption("--xcell-log-dir"):
        shutil.rmtree(run_dir, ignore_errors=True)


@pytest.fixture
def xcell_vehicle(request: Any, tmp_path_factory: Any):
    """One started, connected, lockstep X-Cell (module docstring); stopped after the test."""
    from autopilot.harness.vehicle import SimVehicle

    kw = _marker_kwargs(request, "xcell_vehicle")
    kw.setdefault("speedup", request.config.getoption("--xcell-speedup"))
    run_dir = _run_dir(request, tmp_path_factory)
    v = SimVehicle.start(run_dir, **kw)
    request.node.__dict__.setdefault(_KEY, []).append(v)
    try:
        yield v
    finally:
        v.stop()
        _finish(request, run_dir)


@pytest.fixture
def xcell_fleet(request: Any, tmp_path_factory: Any):
    """N started, connected X-Cells (module docstring); stopped after the test."""
    from autopilot.harness.vehicle import Fleet

    kw = _marker_kwargs(request, "xcell_fleet")
    param = getattr(request, "param", None)
    if isinstance(param, int):
        kw["n"] = param
    elif isinstance(param, dict):
        kw.update(param)
    n = int(kw.pop("n", 2))
    kw.setdefault("speedup", request.config.getoption("--xcell-speedup"))
    run_dir = _run_dir(request, tmp_path_factory)
    fleet = Fleet.start(n, run_dir, **kw)
    request.node.__dict__.setdefault(_KEY, []).extend(fleet.vehicles)
    try:
        yield fleet
    finally:
        fleet.stop()
        _finish(request, run_dir)
