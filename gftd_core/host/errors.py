"""Errors that the CLI turns into one-line messages with a non-zero exit.

Every error raised on bad user input derives from :class:`GftdError`; the CLI
prints ``error: <message>`` and exits with :attr:`GftdError.exit_code`.
"""

from __future__ import annotations


class GftdError(Exception):
    """Base class of all user-facing errors (bad input, bad plugin, bad file)."""

    exit_code: int = 2


class PluginError(GftdError):
    """A plugin failed to import, raised in its hook, or registered badly."""


class DuplicateComponentError(PluginError):
    """Two providers registered the same component name for one kind."""


class UnknownComponentError(GftdError):
    """A component name that no installed plugin provides."""


class ParameterError(GftdError):
    """Parameters for a component failed validation against its model."""


class SamplingError(GftdError):
    """Sampling hit a numerical failure (non-finite guidance, say)."""


class DataError(GftdError):
    """A data file or data root is missing, malformed or fails verification."""


class ResourceError(GftdError):
    """A request would exceed a resource bound (the sampling memory bound, say)."""


class DeviceError(GftdError):
    """A device was asked for that this machine lacks (``--device cuda`` without CUDA, say)."""


class GftdWarning(UserWarning):
    """Input that is accepted but likely not what was meant (a guidance term that guides no step, say);
    ``gftd`` prints it as one ``warning: <message>`` line on stderr."""
