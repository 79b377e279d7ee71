"""The parser every command shares: argparse with the package's one-line error format."""
from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

from zmp_pathfollow.description import DEFAULT_URDF
from zmp_pathfollow.gait import DEFAULT_GAIT


class OneLineParser(argparse.ArgumentParser):
    """argparse with the package's one-line error format (`error: ...`, exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print `error: <message> (see --help)` on stderr and exit with status 2 (no usage block)."""
        self.exit(2, f"error: {message} (see --help)\n")


def add_model_options(p: argparse.ArgumentParser) -> None:
    """`--gait FILE` and `--urdf FILE`, the shipped gait and model by default."""
    p.add_argument("--gait", type=Path, default=DEFAULT_GAIT, metavar="FILE",
                   help="gait file (zmp-pathfollow-gait/1 or /2); default: the shipped gait")
    p.add_argument("--urdf", type=Path, default=DEFAULT_URDF, metavar="FILE",
                   help="robot URDF; default: models/biped_planar.urdf")


# -- argument types: each refuses a bad value in argparse's one line, naming the option ----------------
def positive_int(text: str) -> int:
    """A count >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (a time constant, a standard deviation)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value


def speed_schedule(text: str) -> tuple[tuple[int, float], ...]:
    """K:V[,K:V...] -> ((K, V), ...): from step K, the target speed V [m/s]."""
    pairs = []
    for item in text.split(","):
        parts = item.split(":")
        try:
            if len(parts) != 2:
                raise ValueError
            pairs.append((int(parts[0]), float(parts[1])))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected K:V[,K:V...] (from step K, speed V in m/s), got {text!r}") \
                from None
    return tuple(pairs)


def comma_choices(choices: tuple[str, ...]) -> Callable[[str], tuple[str, ...]]:
    """The type of a comma-separated list of names, each one of `choices`."""
    def names(text: str) -> tuple[str, ...]:
        out = tuple(text.split(","))
        unknown = [name for name in out if name not in choices]
        if unknown:
            raise argparse.ArgumentTypeError(f"unknown {unknown[0]!r} (choose from {', '.join(choices)})")
        return out
    return names
