"""What a result, dataset or checkpoint records about where it came from."""

from __future__ import annotations

import importlib.metadata

from basis_bench.version import __version__

VERSIONED_PACKAGES = (
    "basis-bench",
    "gymnasium",
    "minigrid",
    "highway-env",
    "numpy",
    "torch",
    "minari",
    "h5py",
)


def package_versions() -> dict[str, str | None]:
    """Installed versions of basis-bench and the packages its numbers depend on."""
    versions = {}
    for package in VERSIONED_PACKAGES:
        try:
            versions[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            versions[package] = None
    if versions["basis-bench"] is None:  # running from a source tree that is not installed
        versions["basis-bench"] = __version__
    return versions
