"""arena: robustness evaluation and tournaments for multi-agent RL on the particle worlds."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("arena")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
