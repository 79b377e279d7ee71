"""Build of the native route's C++ extension, `zmp_pathfollow._stepper` (metadata: pyproject.toml).

It compiles Pinocchio's algorithms from the headers shipped in the `libpinocchio` wheel (with Eigen
from `cmeel-eigen` and Boost from `cmeel-boost`, all build requirements), so the extension links to
nothing but Python and carries no ABI tie to the installed `pin`. A built (non-editable) package also
carries a copy of `models/biped_planar.urdf`, its default model (`description.DEFAULT_URDF`).
"""
import shutil
import sys
from pathlib import Path

from pybind11.setup_helpers import Pybind11Extension, build_ext
from setuptools import setup
from setuptools.command.build_py import build_py

MODEL = Path("models") / "biped_planar.urdf"


class build_py_with_model(build_py):
    """build_py, plus the top-level model copied into the built package's data."""

    def run(self) -> None:
        super().run()
        target = Path(self.build_lib) / "zmp_pathfollow" / "data" / MODEL.name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(MODEL, target)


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

setup(ext_modules=[stepper], cmdclass={"build_ext": build_ext, "build_py": build_py_with_model})
