"""`python -m scripts.design_gait`: the `zmp-design` command (`zmp_pathfollow.cli.design`) run from the repository."""
from zmp_pathfollow.cli.design import main, parser

__all__ = ["main", "parser"]

if __name__ == "__main__":
    raise SystemExit(main(prog="python -m scripts.design_gait"))
