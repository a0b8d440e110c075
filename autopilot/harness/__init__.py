"""Public test harness: start simulated X-Cells, talk MAVLink to them, judge their flights.

* :mod:`autopilot.harness.launch` - start/stop ``xcell-vehicle`` children, free instance numbers;
* :mod:`autopilot.harness.link` - a connected pymavlink link that waits on SIM time;
* :mod:`autopilot.harness.vehicle` - :class:`SimVehicle` (process + link + truth log) and :class:`Fleet`;
* :mod:`autopilot.harness.pytest_plugin` - the ``xcell_vehicle`` / ``xcell_fleet`` fixtures;
* :mod:`autopilot.harness.mission_run` - ``xcell-mission run``.
"""
