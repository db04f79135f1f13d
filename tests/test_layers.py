"""The package's layers (the import-linter contracts in pyproject.toml):
command line > simulator tools > replay, figures > runtime > monitor. The
contracts hold on the tree, they catch an upward import planted in a copy of
it, and the daemon's process loads neither matplotlib, the simulator nor the
replay."""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
LINT_IMPORTS = pathlib.Path(sys.executable).with_name("lint-imports")


def _lint_imports(root: pathlib.Path) -> subprocess.CompletedProcess:
    """lint-imports on the package under ``root`` (its own pyproject.toml),
    in a fresh process whose ``monitor`` is the one under ``root``."""
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache", "--config", str(root / "pyproject.toml")],
        cwd=root, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
        capture_output=True, text=True, timeout=300,
    )


def test_layers_kept():
    r = _lint_imports(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 broken" in r.stdout


@pytest.mark.parametrize(
    ("module", "planted", "broken"),
    [
        # the runtime reaching up into the replay (inside a function: still an import)
        ("monitor/runtime/metrics.py", "def _planted():\n    from monitor.replay import engine\n",
         "monitor.runtime.metrics -> monitor.replay.engine"),
        # the bus edge loading matplotlib, which the daemon then would too
        ("monitor/busio/units.py", "import matplotlib\n", "monitor.busio.units -> matplotlib"),
        # the replay reaching up into the simulator's tools
        ("monitor/replay/verdict.py", "from monitor.sim import replay_set\n",
         "monitor.replay.verdict -> monitor.sim.replay_set"),
    ],
)
def test_planted_upward_import_is_caught(tmp_path, module, planted, broken):
    shutil.copytree(ROOT / "monitor", tmp_path / "monitor", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    assert _lint_imports(tmp_path).returncode == 0  # the copy itself is clean
    target = tmp_path / module
    target.write_text(target.read_text() + "\n\n" + planted)
    r = _lint_imports(tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "BROKEN" in r.stdout
    assert broken in r.stdout, r.stdout


def test_daemon_process_is_lean():
    """Importing the daemon and building the monitor core (every lazy import
    of the run path) loads no matplotlib, simulator or replay module."""
    code = (
        "import json, sys\n"
        "import monitor.cli, monitor.cli.run, monitor.runtime.daemon\n"
        "from monitor.config.loader import default_config_path, load_config_and_mapping\n"
        "from monitor.runtime.core import build_core\n"
        "cfg, mapping = load_config_and_mapping(default_config_path())\n"
        "build_core(cfg, mapping)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    loaded = json.loads(r.stdout.splitlines()[-1])
    assert "monitor.runtime.core" in loaded and "monitor.pipeline" in loaded
    forbidden = ("matplotlib", "monitor.sim", "monitor.replay", "monitor.plots")
    assert [m for m in loaded if any(m == f or m.startswith(f + ".") for f in forbidden)] == []
