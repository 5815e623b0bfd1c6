"""oc_drake: OmniContact for the Unitree G1, built as a Drake systems diagram."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("oc-drake")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0+unknown"
