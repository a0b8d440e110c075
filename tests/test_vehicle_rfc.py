"""Process test (real SITL + autopilot, lockstep; truth from the SITL log): a tail-rotor fault
injected mid-hover through the scenario is detected within a stated time, and XC_RFC_MODE
changed in flight while hovering (1 -> 0, swapping the gains back if a redesign was swapped in)
leaves the vehicle within 0.5 m."""

from __future__ import annotations

import numpy as np

from autopilot.cli.faults import Flight
from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances
from autopilot.reconfig.campaign import FlightPlan, Scenario, scenario_toml
from sitl.truthlog import load_truth

T_FAULT_S = 30.0
#: stated detection time: the monitor's persistence (0.5 s) plus its filter (tau 0.5 s) plus the
#: STATUSTEXT path (GCS poll, 10 Hz position stream that stamps sim time)
DETECT_WITHIN_S = 3.0


def test_fault_detected_and_mode_change_in_hover_is_bumpless(tmp_path):
    plan = FlightPlan(t_fault_s=T_FAULT_S)
    sc = Scenario("tail60", ({"kind": "tail_rotor", "factor": 0.6},))
    scen = tmp_path / "scenario.toml"
    scen.write_text(scenario_toml(sc, plan))
    (inst,) = free_instances(1)
    v = VehicleProcess(VehicleConfig(instance=inst, speedup=0.0, seed=5, scenario=str(scen),
                                     log_dir=str(tmp_path / "logs"), state_dir=str(tmp_path / "state")))
    v.start()
    fl = None
    try:
        fl = Flight(v.tcp_port, wall_timeout_s=400.0)
        MAV = fl.MAV
        assert fl.set_param("XC_RFC_MODE", 1)
        fl.set_mode("GUIDED")
        assert fl.wait(lambda: fl.healthy and fl.pos is not None, 60.0)
        while fl.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            fl.wait_sim(fl.sim_s + 1.0)
        z0 = fl.pos[2]
        assert fl.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0) in (0, 5)
        assert fl.wait(lambda: fl.pos[2] < z0 - 9.7, 60.0)
        assert fl.sim_s < T_FAULT_S - 8.0, "take-off too late for the monitor to learn its band"
        detected = fl.wait(lambda: any(x.startswith("RFC: fault detected") for _, x in fl.texts),
                           20.0 + T_FAULT_S - fl.sim_s)
        assert detected, "\n".join(f"{t:.2f} {x}" for t, x in fl.texts)
        t_det = next(t for t, x in fl.texts if x.startswith("RFC: fault detected"))
        assert T_FAULT_S <= t_det <= T_FAULT_S + DETECT_WITHIN_S, (t_det, fl.texts)
        fl.wait_sim(T_FAULT_S + 10.0)
        t_switch = fl.sim_s
        assert fl.set_param("XC_RFC_MODE", 0)
        fl.wait_sim(t_switch + 6.0)
        texts = [x for _, x in fl.texts]
    finally:
        if fl is not None:
            fl.close()
        v.stop()
    assert any(x.startswith("RFC: mode 0") for x in texts)
    for x in texts:  # every swap (redesign or back to fixed gains) reports its command step
        if "swapped in" in x:
            step = float(x.rsplit("step ", 1)[1].split(" rad")[0])
            assert step < 1e-9, x
    _, tr = load_truth(v.truth_path())
    t = tr["t_s"]
    pos = np.column_stack([tr["x_n"], tr["y_e"], tr["z_d"]])
    i0 = int(np.searchsorted(t, t_switch - 0.5))
    sel = (t >= t_switch - 0.5) & (t <= t_switch + 5.0)
    dev = np.linalg.norm(pos[sel] - pos[i0], axis=1)
    assert dev.max() < 0.5, f"moved {dev.max():.2f} m after the mode change"
    assert not np.any(tr["on_ground"][sel] > 0.5)
