"""A started and connected simulated X-Cell (:class:`SimVehicle`) and a set of them (:class:`Fleet`).

    with SimVehicle.start("run") as v:       # free instance, lockstep, logs in run/logs
        v.set_mode("GUIDED"); v.arm(); v.takeoff(10)
        v.wait_sim(5.0)
        header, truth = v.truth()              # the SITL truth log so far (sitl.truthlog.load_truth)
        assert abs(truth["z_d"][-1] + 10) < 1.5

:class:`SimVehicle` joins a :class:`~autopilot.harness.launch.VehicleProcess` and a
:class:`~autopilot.harness.link.VehicleLink`; every method of the link (``arm``, ``takeoff``,
``wait_until``, ``command``...) is available on the vehicle itself. :meth:`SimVehicle.truth`
reads the truth log while the SITL still writes it: it asks the SITL to ``flush`` its buffer
(control socket) and then loads every complete record.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator, Sequence
from typing import Any

from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances, release_instance
from autopilot.harness.link import LinkError, VehicleLink
from autopilot.harness.sitl_control import control_command, control_status


class SimVehicle:
    """A vehicle process and a link to it (see the module docstring)."""

    def __init__(self, process: VehicleProcess, link: VehicleLink | None = None) -> None:
        self.process = process
        self.link = link
        self._stopped = False

    # --- starting ---------------------------------------------------------------------------------
    @classmethod
    def start(cls, run_dir: str | os.PathLike, *, instance: int | None = None, speedup: float = 0.0,
              seed: int = 0, scenario: str | None = None, scenario_text: str | None = None,
              home: str | None = None, autopilot_args: Sequence[str] = (), sitl_args: Sequence[str] = (),
              mavlink: Sequence[str] = (), connect: bool = True, wall_timeout_s: float = 90.0,
              rates: dict[str, float] | None = None) -> SimVehicle:
        """Start ``xcell-vehicle`` on a free instance (or ``instance``) with its logs in
        ``run_dir/logs`` and its parameters in ``run_dir/state``, and connect to it over TCP.
        ``scenario_text``: a scenario TOML written to ``run_dir/scenario.toml``."""
        run_dir = os.fspath(run_dir)
        os.makedirs(run_dir, exist_ok=True)
        if scenario_text is not None:
            scenario = os.path.join(run_dir, "scenario.toml")
            with open(scenario, "w", encoding="utf-8") as f:
                f.write(scenario_text)
        if instance is None:
            (instance,) = free_instances(1)
        cfg = VehicleConfig(instance=instance, speedup=speedup, seed=seed, scenario=scenario, home=home,
                            log_dir=os.path.join(run_dir, "logs"), state_dir=os.path.join(run_dir, "state"),
                            autopilot_args=list(autopilot_args), sitl_args=list(sitl_args),
                            mavlink=list(mavlink), cwd=run_dir)
        proc = VehicleProcess(cfg)
        try:
            proc.start()
        except BaseException:
            release_instance(instance)
            raise
        v = cls(proc)
        if connect:
            try:
                v.connect(wall_timeout_s=wall_timeout_s, rates=rates)
            except BaseException:
                v.stop()
                raise
        return v

    def connect(self, wall_timeout_s: float = 90.0, rates: dict[str, float] | None = None) -> VehicleLink:
        """Connect the link (TCP 5760+10N) and wait for the vehicle's HEARTBEAT."""
        p = self.process
        self.link = VehicleLink.connect(f"tcp:127.0.0.1:{p.tcp_port}", target_system=p.sysid,
                                        wall_timeout_s=wall_timeout_s, alive=p.alive,
                                        diagnostics=self.diagnostics, rates=rates)
        return self.link

    # --- what tests use ---------------------------------------------------------------------------
    @property
    def mavlink(self) -> Any:
        """The connected pymavlink ``mavutil`` connection."""
        return self._link().mavlink

    @property
    def instance(self) -> int:
        return self.process.instance

    @property
    def sysid(self) -> int:
        return self.process.sysid

    @property
    def sim_s(self) -> float:
        return self._link().sim_s

    def _link(self) -> VehicleLink:
        if self.link is None:
            raise LinkError("vehicle not connected (SimVehicle.connect())")
        return self.link

    def wait_sim(self, seconds: float) -> float:
        """Let ``seconds`` of sim time pass (pumping the link); returns the sim time."""
        return self._link().wait_sim(seconds)

    def __getattr__(self, name: str) -> Any:  # arm, takeoff, set_mode, wait_until, ...
        if name.startswith("_") or name in ("process", "link"):
            raise AttributeError(name)
        link = self.__dict__.get("link")
        if link is None or not hasattr(link, name):
            raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")
        return getattr(link, name)

    # --- logs -------------------------------------------------------------------------------------
    @property
    def truth_path(self) -> str | None:
        return self.process.truth_path()

    def tlog_paths(self) -> list[str]:
        return self.process.tlog_paths()

    @property
    def log_dir(self) -> str:
        return self.process.cfg.log_dir

    def truth(self) -> tuple[dict, Any]:
        """``(header, records)`` of the SITL truth log up to now (``sitl.truthlog.load_truth``);
        while the SITL runs, it is asked to flush its buffered records first."""
        from sitl.truthlog import load_truth

        if self.process.alive():
            try:
                control_command(self.instance, "flush")
            except TimeoutError:  # an old SITL without 'flush', or a busy one: what is on disk
                pass
        path = self.truth_path
        if path is None:
            raise LinkError(f"no truth log in {self.log_dir}\n{self.diagnostics()}")
        return load_truth(path)

    def sitl_status(self) -> dict:
        """The SITL's ``status`` reply (control socket), parsed."""
        return control_status(self.instance)

    def diagnostics(self) -> str:
        """Where the logs are and the end of the vehicle's stderr (for failure messages)."""
        p = self.process
        return (f"[vehicle instance {p.instance}: truth log {p.truth_path()}, tlogs {p.tlog_paths()}, "
                f"stderr {p.stderr_path}]\n--- stderr (end) ---\n{p.stderr_tail(2500)}")

    # --- stopping ---------------------------------------------------------------------------------
    def stop(self, timeout_s: float = 15.0) -> tuple[dict | None, Any]:
        """Close the link, stop the processes; returns ``(header, truth)`` of the whole run
        (``(None, None)`` if there is no truth log)."""
        from sitl.truthlog import load_truth

        if not self._stopped:
            self._stopped = True
            if self.link is not None:
                self.link.close()
            self.process.stop(timeout_s)
        path = self.truth_path
        return load_truth(path) if path else (None, None)

    def __enter__(self) -> SimVehicle:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def __repr__(self) -> str:
        return f"SimVehicle(instance={self.instance}, sysid={self.sysid})"


class Fleet:
    """N vehicles on distinct free instances, each in ``run_dir/vehicle-<k>``.

    Vehicles are started from the calling thread (their PDEATHSIG follows it) and connected
    afterwards, so their start-ups overlap. ``fleet[k]`` is a :class:`SimVehicle`."""

    def __init__(self, vehicles: list[SimVehicle]) -> None:
        self.vehicles = vehicles

    @classmethod
    def start(cls, n: int, run_dir: str | os.PathLike, *, speedup: float = 0.0, seed: int = 0,
              seeds: Sequence[int] | None = None, wall_timeout_s: float = 120.0, **kw: Any) -> Fleet:
        """Start ``n`` vehicles (seed ``seed + k`` unless ``seeds`` given); ``kw`` as
        :meth:`SimVehicle.start` (scenario, home, autopilot_args, ...)."""
        instances = free_instances(n)
        vehicles: list[SimVehicle] = []
        try:
            for k, inst in enumerate(instances):
                s = seeds[k] if seeds is not None else seed + k
                vehicles.append(SimVehicle.start(os.path.join(os.fspath(run_dir), f"vehicle-{k}"),
                                                 instance=inst, speedup=speedup, seed=s, connect=False, **kw))
            deadline = time.monotonic() + wall_timeout_s
            for v in vehicles:
                v.connect(wall_timeout_s=max(5.0, deadline - time.monotonic()))
        except BaseException:
            for v in vehicles:
                v.stop()
            for inst in instances[len(vehicles):]:
                release_instance(inst)
            raise
        return cls(vehicles)

    def __len__(self) -> int:
        return len(self.vehicles)

    def __getitem__(self, k: int) -> SimVehicle:
        return self.vehicles[k]

    def __iter__(self) -> Iterator[SimVehicle]:
        return iter(self.vehicles)

    def wait_sim(self, seconds: float) -> None:
        """Let ``seconds`` of sim time pass on every vehicle (each on its own clock)."""
        targets = [v.sim_s + seconds for v in self.vehicles]
        for v, t in zip(self.vehicles, targets):
            v.link.wait_sim_until(t)

    def stop(self) -> None:
        for v in self.vehicles:
            v.stop()

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
