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
        )
    ]
)
