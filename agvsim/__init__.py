"""agvsim: physics-in-the-loop closed-loop simulator of a fish-eye vision-guided tracked AGV."""

from importlib import metadata

try:
    __version__ = metadata.version("agvsim")
except metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
