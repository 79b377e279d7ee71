"""The parser every command shares: argparse with the package's one-line error format."""
from __future__ import annotations

import argparse


class OneLineParser(argparse.ArgumentParser):
    """argparse with the package's one-line error format (`error: ...`, exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {message} (see --help)\n")
