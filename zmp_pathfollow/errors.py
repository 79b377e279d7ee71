"""Package exceptions. Each carries the diagnostic it reports (which file, element, key or value)."""
from __future__ import annotations


class ZmpPathfollowError(Exception):
    """Root of every error this package raises on purpose."""


class ModelError(ZmpPathfollowError):
    """A URDF or robot description that cannot be used: names the file and the element."""

    def __init__(self, message: str, *, path: str | None = None, element: str | None = None):
        self.path = path
        self.element = element
        super().__init__(f"{path}: {message}" if path else message)


class GaitError(ZmpPathfollowError):
    """A gait file that does not follow `zmp-pathfollow-gait/1` or `/2`, or a gait a tool cannot take: names
    the file and the key."""

    def __init__(self, message: str, *, path: str | None = None, key: str | None = None):
        self.path = path
        self.key = key
        super().__init__(f"{path}: {message}" if path else message)


class ControlError(ZmpPathfollowError):
    """The control law cannot be evaluated (e.g. the s-acceleration denominator vanishes)."""

    def __init__(self, message: str, *, s: float | None = None, value: float | None = None):
        self.s = s
        self.value = value
        super().__init__(message)


class OptionError(ZmpPathfollowError):
    """A run option that cannot be used (non-positive count or step, unwritable output): names it."""

    def __init__(self, message: str, *, option: str | None = None, value: object = None):
        self.option = option
        self.value = value
        super().__init__(f"{option}: {message}" if option else message)


class DesignError(ZmpPathfollowError):
    """A gait design request that cannot be served: names the setting and its value."""

    def __init__(self, message: str, *, setting: str | None = None, value: object = None):
        self.setting = setting
        self.value = value
        super().__init__(message)


class DesignFailure(DesignError):
    """The optimiser ended without a usable gait (the request itself was valid): carries what the
    optimiser said (`optimizer_message`) and why its gait could not be used (`cause`)."""

    def __init__(self, message: str, *, optimizer_message: str | None = None, cause: str | None = None):
        self.optimizer_message = optimizer_message
        self.cause = cause
        super().__init__(message)


class DependencyError(ZmpPathfollowError):
    """An optional part of the package that is not installed: names it and how to get it."""

    def __init__(self, message: str, *, dependency: str | None = None):
        self.dependency = dependency
        super().__init__(message)


class PoincareError(ZmpPathfollowError):
    """The full-order Poincaré map cannot be evaluated or its fixed point found: `reason` says which
    (a simulator failure reason, "no_orbit" or "no_convergence")."""

    def __init__(self, message: str, *, reason: str | None = None):
        self.reason = reason
        super().__init__(message)


class IdentificationError(ZmpPathfollowError):
    """The torso's parameters cannot be estimated from the samples: `samples` how many there were,
    `condition` the column-scaled regressor's condition number (None if not computed)."""

    def __init__(self, message: str, *, samples: int | None = None, condition: float | None = None):
        self.samples = samples
        self.condition = condition
        super().__init__(message)
