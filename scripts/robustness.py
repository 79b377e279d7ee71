"""`python -m scripts.robustness`: the `zmp-robustness` command (`zmp_pathfollow.cli.robustness`), run from the
repository."""
from zmp_pathfollow.cli.robustness import main, parser

__all__ = ["main", "parser"]

if __name__ == "__main__":
    raise SystemExit(main(prog="python -m scripts.robustness"))
