"""`python -m scripts.analyse`: the `zmp-analyse` command (`zmp_pathfollow.cli.analyse`) run from the repository."""
from zmp_pathfollow.cli.analyse import main, parser

__all__ = ["main", "parser"]

if __name__ == "__main__":
    raise SystemExit(main(prog="python -m scripts.analyse"))
