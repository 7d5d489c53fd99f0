"""Build of the servo step's compiled kernel; everything else is in pyproject.toml.

``qpflip.servo._kernel`` (src/qpflip/servo/_kernel.c; docs/benchmarks.md, "Compiled kernel") is
plain C on the CPython API: no numpy headers, no dependency beyond a C compiler. It is optional:
where it does not build, pip installs qpflip without it and the servo runs its pure-Python path,
which gives the same results bit for bit (tests/test_servo_kernel.py), more slowly.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "qpflip.servo._kernel",
            sources=["src/qpflip/servo/_kernel.c"],
            # No fused multiply-add: the kernel's sums round as numpy's do (the C file's header).
            extra_compile_args=["-O2", "-ffp-contract=off"],
            optional=True,
        )
    ]
)
