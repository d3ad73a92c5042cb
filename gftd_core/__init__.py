"""gftd: guided full-trajectory diffusion for joint pedestrian trajectory prediction."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("gftd")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+unknown"

from gftd_core import _compat

_compat.install()
