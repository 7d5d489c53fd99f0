"""Build of the compiled kernels; everything else is in pyproject.toml.

``qpflip.servo._kernel`` (src/qpflip/servo/_kernel.c; docs/benchmarks.md, "Compiled kernel"),
``qpflip.servo._daqp`` (src/qpflip/servo/_daqp.c, daqp's C functions called without its binding;
docs/servo.md) and ``qpflip.sim._render`` (src/qpflip/sim/_render.c, the camera's marker discs)
are plain C on the CPython API: no numpy headers, no dependency beyond a C compiler. They are
optional: where one does not build, pip installs qpflip without it and its Python path runs
instead, with the same results bit for bit (tests/test_servo_kernel.py,
tests/test_daqp_direct.py, tests/test_camera_render.py), more slowly.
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
        ),
        Extension(
            "qpflip.servo._daqp",
            sources=["src/qpflip/servo/_daqp.c"],
            # daqp's own C functions, found at run time in its loaded extension (the C file's header).
            extra_compile_args=["-O2"],
            libraries=["dl"],
            optional=True,
        ),
        Extension(
            "qpflip.sim._render",
            sources=["src/qpflip/sim/_render.c"],
            extra_compile_args=["-O2", "-ffp-contract=off"],  # (as above: products not fused)
            optional=True,
        ),
    ]
)
