"""The package's commands: one module per command, each with `parser()` and `main(argv) -> int`.

Installed as console scripts (`zmp-walk`, `zmp-design`, `zmp-bench`; `pyproject.toml`) and run by the
thin `python -m scripts.*` wrappers from the repository.
"""
