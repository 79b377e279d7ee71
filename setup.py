"""Build of the native route's C++ extension, `zmp_pathfollow._stepper` (metadata: pyproject.toml).

It compiles Pinocchio's algorithms from the headers shipped in the `libpinocchio` wheel (with Eigen
from `cmeel-eigen` and Boost from `cmeel-boost`, all build requirements), so the extension links to
nothing but Python and carries no ABI tie to the installed `pin`. A built (non-editable) package also
carries a copy of `models/biped_planar.urdf`, its default model (`description.DEFAULT_URDF`).

Every `zmp_pathfollow/_stepper*.cpp` is one translation unit of the extension; they compile in parallel
(one job per core; `NPY_NUM_BUILD_JOBS` sets the number), so a split into units of similar size cuts
the compile's wall time on a multi-core machine.

The extension is optional: without a C++17 compiler (or the Python headers), or when its compile
fails, the install still succeeds, without `_stepper`, and the package runs the numpy reference route.
"""
import re
import shutil
import sys
from pathlib import Path

from pybind11.setup_helpers import ParallelCompile, Pybind11Extension, build_ext
from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.errors import CCompilerError, CompileError, ExecError, LinkError, PlatformError

MODEL = Path("models") / "biped_planar.urdf"
SOURCES = sorted(str(path) for path in Path("zmp_pathfollow").glob("_stepper*.cpp"))
HEADERS = sorted(str(path) for path in Path("zmp_pathfollow").glob("_stepper*.hpp"))
NAME = "zmp_pathfollow._stepper"
FALLBACK = "the package will run the numpy reference route (about 10x slower)"
# what a missing or failing compiler raises from inside build_extension (a missing one: CompileError)
BUILD_ERRORS = (CCompilerError, CompileError, ExecError, LinkError, PlatformError)


def warn(reason: str) -> None:
    """One line on stderr (pip shows it with -v; the package itself says so once at import)."""
    print(f"warning: {NAME} not built ({reason}); {FALLBACK}", file=sys.stderr, flush=True)


def failure(error: Exception) -> str:
    """Why the build failed, short: a failed command's own messages are already on the screen above."""
    text = " ".join(str(error).split())
    status = re.search(r"exit status (-?\d+)", text)
    if status:
        return f"{type(error).__name__}: the compiler or linker exited with status {status.group(1)}, messages above"
    return f"{type(error).__name__}: {text[:200] or 'no message'}"


class build_py_with_model(build_py):
    """build_py, plus the top-level model copied into the built package's data."""

    def run(self) -> None:
        """Build the package, then copy the model into its `data` folder."""
        super().run()
        target = Path(self.build_lib) / "zmp_pathfollow" / "data" / MODEL.name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(MODEL, target)


class optional_build_ext(build_ext):
    """pybind11's build_ext, where a failed compile or link of the extension is a warning, not an error.

    The extension is also marked `optional`, which is what keeps setuptools (>= 64.0.3) from copying
    the missing library into the source tree in an editable install.
    """

    def build_extension(self, ext) -> None:
        """Build `ext`; a compiler or linker error leaves it out with one warning line."""
        try:
            super().build_extension(ext)
        except BUILD_ERRORS as error:
            warn(failure(error))


def cmeel_include() -> str | None:
    """The `cmeel.prefix/include` folder on sys.path that holds Pinocchio's and Eigen's headers, if any."""
    for entry in sys.path:
        include = Path(entry) / "cmeel.prefix" / "include"
        if (include / "pinocchio" / "algorithm" / "crba.hpp").is_file() and (include / "eigen3" / "Eigen").is_dir():
            return str(include)
    return None


def stepper() -> list[Pybind11Extension]:
    """The extension, or none (with a warning) when the headers it compiles against are missing."""
    include = cmeel_include()
    if include is None:
        warn("Pinocchio and Eigen headers not found: build requirements libpinocchio, cmeel-eigen")
        return []
    return [Pybind11Extension(
        NAME,
        SOURCES,
        depends=HEADERS,
        include_dirs=[include, str(Path(include) / "eigen3")],
        # the compile definitions of Pinocchio's CMake target (its joint variant has more than 20 types)
        define_macros=[("BOOST_MPL_LIMIT_LIST_SIZE", "30"), ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
                       ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None), ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
                       ("NDEBUG", None)],
        # no fused multiply-add even where CFLAGS target a CPU that has it: the extension's arithmetic
        # stays numpy's, operation for operation (the routes' bit-for-bit comparisons)
        extra_compile_args=["-O3", "-g0", "-ffp-contract=off"],
        cxx_std=17,
        optional=True,
    )]


ParallelCompile("NPY_NUM_BUILD_JOBS").install()
setup(ext_modules=stepper(), cmdclass={"build_ext": optional_build_ext, "build_py": build_py_with_model})
