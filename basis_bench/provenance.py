"""What a result, dataset or checkpoint records about where it came from."""

from __future__ import annotations

import functools
import importlib.metadata
import platform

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


def cpu_description() -> dict[str, str | None]:
    """The CPU a number was computed on: its model name and torch's CPU capability (the vector
    kernels it dispatches to, e.g. ``AVX2``, ``AVX512``). The same code and seed gave other
    floats on another CPU (``docs/decisions.md``, 2026-12-23), so bit-identical numbers are
    expected only where both agree."""
    return dict(_cpu_description())


@functools.cache
def _cpu_description() -> dict[str, str | None]:
    model = None
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            names = (line.split(":", 1)[1] for line in cpuinfo if line.startswith("model name"))
            model = next(names, "").strip()
    except OSError:
        pass
    try:
        import torch

        capability = str(torch.backends.cpu.get_cpu_capability())
    except (ImportError, AttributeError):
        capability = None
    return {"model": model or platform.processor() or None, "torch_capability": capability}
