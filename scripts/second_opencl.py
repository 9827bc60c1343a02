"""The kernel tests again on a second OpenCL implementation, the only one in the process.

    OCL_ICD_VENDORS=/etc/OpenCL/vendors/pocl.icd python scripts/second_opencl.py [PYTEST ARG ...]

``.ci/run`` installs Debian's PoCL (``pocl-opencl-icd``: PoCL 3.1 on LLVM 15, where
pyopencl's wheel carries PoCL 3.0-rc2 on LLVM 14) and runs this with ``OCL_ICD_VENDORS``
naming its ICD file alone. pyopencl's loader then loads that file only: neither the
wheel's PoCL nor Oclgrind is seen, so the tests' default device is Debian's PoCL. Without
the variable the loader reads ``/etc/OpenCL/vendors`` and the wheel's own ICD file both,
and both PoCLs are seen in one process (docs/robustness.md).

This prints the platform, its version and the library it comes from, and refuses
(exit 2) unless exactly one platform with one device is seen and that library is not
pyopencl's own. It then runs :data:`TESTS` with pytest, less :data:`SKIP` (extra
arguments are passed on), and exits with pytest's status.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import pyopencl as cl
import pytest

REPO = Path(__file__).resolve().parents[1]

#: The tests whose results depend on the OpenCL implementation: the kernels against
#: their NumPy references, the layouts and vector widths that must give the same bits,
#: and edge cases (particles on a force's point, overflowing pairs, counts around the
#: work-group size). Left out, to keep the step near 4 minutes on two cores: parameter
#: sweeps of the same kernels (every pairwise layout, every integrator lane width,
#: every collider with every integrator) and long runs (orbits, the shipped scenes at
#: their full length), which build or run the same code again.
TESTS = (
    "tests/test_kernels.py",
    "tests/test_forces.py",
    "tests/test_grid.py",
    "tests/test_emitters.py",
    "tests/test_padding.py",
    "tests/test_render.py",
    "tests/test_render_color.py",
    "tests/test_render_splat.py",
    "tests/test_pairwise_variants.py::test_tuned_layout_of_this_device",
    "tests/test_pairwise_variants.py::test_coincident_and_overflowing_pairs_stay_finite",
    "tests/test_pairwise_variants.py::test_far_and_near_scales_keep_float32_precision",
    "tests/test_integrators.py::test_one_step_matches_numpy",
    "tests/test_integrators.py::test_sizes_stay_finite_and_in_bounds",
    "tests/test_integrator_lanes.py::test_check_counts_every_broken_particle_at_every_width",
    "tests/test_colliders.py::test_one_step_matches_numpy",
    "tests/test_systems.py::test_scene_runs_and_renders",
)

#: Left out of the files above (a ``-k`` expression): each point force again in float64
#: (test_every_force_together_matches_numpy builds them all in float64, in one program)
#: and each point force with each falloff shape (test_kernels.py's samples have every
#: shape already). Each variant is a build of its own, about a second.
SKIP = ("not (test_point_force_step_matches_numpy and float64)"
        " and not test_every_point_kind_with_every_falloff_shape_matches_numpy")


class _DlInfo(ctypes.Structure):
    _fields_ = [("dli_fname", ctypes.c_char_p), ("dli_fbase", ctypes.c_void_p),
                ("dli_sname", ctypes.c_char_p), ("dli_saddr", ctypes.c_void_p)]


def library_of(platform: cl.Platform) -> Path | None:
    """The shared library an ICD platform comes from (that of its dispatch table)."""
    dladdr = ctypes.CDLL(None).dladdr
    dladdr.argtypes = [ctypes.c_void_p, ctypes.POINTER(_DlInfo)]
    dispatch = ctypes.cast(platform.int_ptr, ctypes.POINTER(ctypes.c_void_p))[0]
    found = _DlInfo()
    if not dladdr(dispatch, ctypes.byref(found)) or not found.dli_fname:
        return None
    return Path(found.dli_fname.decode()).resolve()


def main(argv: list[str]) -> int:
    platforms = cl.get_platforms()
    for platform in platforms:
        for device in platform.get_devices():
            print(f"OpenCL platform: {platform.version.strip()}\n"
                  f"  library: {library_of(platform) or 'unknown'}\n"
                  f"  device: {device.name.strip()} ({device.version.strip()})", flush=True)
    wheel = Path(cl.__file__).resolve().parent
    if len(platforms) != 1 or len(platforms[0].get_devices()) != 1:
        print(f"second_opencl: expected one platform with one device, found "
              f"{len(platforms)} platforms: set OCL_ICD_VENDORS to one ICD file",
              file=sys.stderr)
        return 2
    library = library_of(platforms[0])
    if library is None or library.is_relative_to(wheel):
        print(f"second_opencl: the platform is pyopencl's own ({library}), not a second "
              "implementation", file=sys.stderr)
        return 2
    tests = [str(REPO / test) for test in TESTS]
    return int(pytest.main(["-p", "no:cacheprovider", "-k", SKIP, *tests, *argv]))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
