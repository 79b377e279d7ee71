"""`python -m scripts.walk`: the `zmp-walk` command (`zmp_pathfollow.cli.walk`) run from the repository."""
from zmp_pathfollow.cli.walk import main, parser

__all__ = ["main", "parser"]

if __name__ == "__main__":
    raise SystemExit(main(prog="python -m scripts.walk"))
