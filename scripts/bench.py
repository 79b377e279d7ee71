"""`python -m scripts.bench`: the `zmp-bench` command (`zmp_pathfollow.cli.bench`) run from the repository."""
from zmp_pathfollow.cli.bench import main, parser

__all__ = ["main", "parser"]

if __name__ == "__main__":
    raise SystemExit(main(prog="python -m scripts.bench"))
