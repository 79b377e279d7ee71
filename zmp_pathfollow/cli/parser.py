"""The parser every command shares: argparse with the package's one-line error format."""
from __future__ import annotations

import argparse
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
