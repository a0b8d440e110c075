"""Code shared by the sitl, autopilot and groundstation processes: frames, units, geodesy and
MAVLink helpers. Nothing here knows the simulated truth."""
