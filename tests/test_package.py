"""The installed package: its console script (what a user types) and its version."""

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import basis_bench


def test_the_installed_console_script_runs():
    script = shutil.which("basis-bench", path=str(Path(sys.executable).parent))
    assert script, "basis-bench is not installed beside this Python: pip install -e ."
    result = subprocess.run([script, "envs"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "BasisRoundabout-v0" in result.stdout
    bad = subprocess.run([script, "run", "--profile", "nope"], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr + bad.stdout


def test_the_version_is_the_one_in_pyproject():
    pyproject = Path(__file__).parents[1] / "pyproject.toml"
    assert basis_bench.__version__ == tomllib.loads(pyproject.read_text())["project"]["version"]


def test_version_flag(capsys):
    import pytest

    from basis_bench.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert (
        exit_.value.code == 0
        and capsys.readouterr().out.strip() == f"basis-bench {basis_bench.__version__}"
    )
