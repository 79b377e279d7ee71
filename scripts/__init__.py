"""The repository's commands as `python -m scripts.<name>`: thin wrappers of `zmp_pathfollow.cli`."""
