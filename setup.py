"""Build of the native route's C++ extension, `zmp_pathfollow._stepper` (metadata: pyproject.toml).

It compiles Pinocchio's algorithms from the headers shipped in the `libpinocchio` wheel (with Eigen
from `cmeel-eigen` and Boost from `cmeel-boost`, all build requirements), so the extension links to
nothing but Python and carries no ABI tie to the installed `pin`.
"""
import sys
from pathlib import Path

from pybind11.setup_helpers import Pybind11Extension, build_ext
from setuptools import setup


def cmeel_include() -> str:
    """The `cmeel.prefix/include` folder on sys.path that holds Pinocchio's and Eigen's headers."""
    for entry in sys.path:
        include = Path(entry) / "cmeel.prefix" / "include"
        if (include / "pinocchio" / "algorithm" / "crba.hpp").is_file() and (include / "eigen3" / "Eigen").is_dir():
            return str(include)
    raise SystemExit("error: Pinocchio and Eigen headers not found (build requirements libpinocchio, cmeel-eigen)")


include = cmeel_include()
stepper = Pybind11Extension(
    "zmp_pathfollow._stepper",
    ["zmp_pathfollow/_stepper.cpp"],
    include_dirs=[include, str(Path(include) / "eigen3")],
    # the compile definitions of Pinocchio's CMake target (its joint variant has more than 20 types)
    define_macros=[("BOOST_MPL_LIMIT_LIST_SIZE", "30"), ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
                   ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None), ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
                   ("NDEBUG", None)],
    extra_compile_args=["-O3", "-g0"],
    cxx_std=17,
)

setup(ext_modules=[stepper], cmdclass={"build_ext": build_ext})
