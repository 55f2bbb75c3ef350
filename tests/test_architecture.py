"""Architecture contracts (import-linter, configured in pyproject.toml) hold, and the check can fail.

Contracts: the estimator core imports no I/O and nothing else of LocAR; the SDK never imports the
servers (except the CLI, which starts them); file formats import no drivers/transports/servers;
no import cycles between top-level packages; drivers, transports and the simulator are independent.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_RUN_LINTER = (
    "import sys\n"
    "from importlinter.cli import lint_imports\n"
    "sys.exit(lint_imports(config_filename=sys.argv[1], no_cache=True))\n"
)


def _lint(config: Path, cwd: Path, pythonpath: list[Path] | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(str(p) for p in pythonpath)
    return subprocess.run(
        [sys.executable, "-c", _RUN_LINTER, str(config)],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=120,
    )


def test_import_contracts_are_kept():
    result = _lint(REPO / "pyproject.toml", REPO)
    assert result.returncode == 0, f"import-linter found a broken contract:\n{result.stdout}{result.stderr}"
    assert "0 broken" in result.stdout


def test_a_forbidden_import_and_a_cycle_are_caught(tmp_path):
    # A copy of the packages with two violations planted: the estimator core importing grpc, and
    # locar.io importing the simulator (which imports locar.io: a cycle between siblings).
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(REPO / "sdk" / "python" / "locar", tmp_path / "src" / "locar", ignore=ignore)
    shutil.copytree(REPO / "server" / "locar_server", tmp_path / "src" / "locar_server", ignore=ignore)
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    (tmp_path / "src" / "locar" / "core" / "arch_probe.py").write_text("import grpc  # planted violation\n")
    (tmp_path / "src" / "locar" / "io" / "arch_probe.py").write_text("import locar.sim  # planted cycle\n")
    result = _lint(tmp_path / "pyproject.toml", tmp_path, [tmp_path / "src"])
    out = result.stdout + result.stderr
    assert result.returncode != 0, out
    assert "locar.core.arch_probe -> grpc" in out
    assert "The estimator core imports no I/O BROKEN" in out
    assert "No import cycles between the top-level packages" in out and "locar.io" in out
