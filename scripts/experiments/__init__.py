"""Experiment scripts: thin drivers of the package that reproduce measured findings in docs/."""
