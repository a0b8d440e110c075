"""Build of the optional compiled fast path ``sitl.model._xcell_c`` (everything else is in
pyproject.toml). ``optional=True``: without a C compiler the install still succeeds and the
model runs on its pure-Python reference implementation."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "sitl.model._xcell_c",
            ["sitl/model/_xcell_c.c"],
            # no fused multiply-add contraction (-std=c99 already implies it for gcc, not for
            # clang) and never -ffast-math: the compiled model reproduces the Python reference
            # operation for operation
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off"],
            optional=True,
        ),
        # the HIL codec's MAVLink 2 framing (sitl/common/hil/codec.py keeps the Python reference)
        Extension(
            "sitl.common.hil._codec_c",
            ["sitl/common/hil/_codec_c.c"],
            extra_compile_args=["-O2", "-std=c99"],
            optional=True,
        ),
        # the IMU's per-sample path (sitl/sensors/imu.py keeps the Python reference; same
        # flags as the model: the samples are bit-identical to the reference's)
        Extension(
            "sitl.sensors._imu_c",
            ["sitl/sensors/_imu_c.c"],
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off"],
            optional=True,
        ),
        # the navigation filter's kernels (autopilot/navigation/ekf.py stays the reference)
        Extension(
            "autopilot.navigation._ekf_c",
            ["autopilot/navigation/_ekf_c.c"],
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off"],
            optional=True,
        ),
        # the LQR step (autopilot/control/controller.py stays the reference)
        Extension(
            "autopilot.control._control_c",
            ["autopilot/control/_control_c.c"],
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off"],
            optional=True,
        ),
        # the rotor-state observer's step (autopilot/observer/observer.py stays the reference)
        Extension(
            "autopilot.observer._observer_c",
            ["autopilot/observer/_observer_c.c"],
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off"],
            optional=True,
        ),
    ]
)
