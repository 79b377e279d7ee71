"""The parser every command shares: argparse with the package's one-line error format."""
from __future__ import annotations

import argparse


class OneLineParser(argparse.ArgumentParser):
    """argparse with the package's one-line error format (`error: ...`, exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print `error: <message> (see --help)` on stderr and exit with status 2 (no usage block)."""
        self.exit(2, f"error: {message} (see --help)\n")
