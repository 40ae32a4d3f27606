"""A plain (non-editable) install works: the wheel carries config/ as package data, found through
importlib.resources, so `companion sim --list` and a short run work from an empty directory."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = [pytest.mark.slow, pytest.mark.interop]


def _run(cmd, cwd, timeout=600, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env)


def test_wheel_installs_and_runs_from_an_empty_directory(tmp_path):
    wheels = tmp_path / "wheels"
    src = tmp_path / "src"  # build from a copy: pip's in-tree build would leave build/ in the checkout
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", "logs", "build", "out", "*.egg-info", "__pycache__", ".ruff_cache", ".hypothesis"))
    b = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(src)], cwd=tmp_path)
    assert b.returncode == 0, b.stdout + b.stderr
    (whl,) = wheels.glob("usv_companion-*.whl")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=True).create(env_dir)  # dependencies from this machine
    py = env_dir / "bin" / "python"
    inst = _run([str(py), "-m", "pip", "install", "--no-deps", "--ignore-installed", "-q", str(whl)], cwd=tmp_path)
    assert inst.returncode == 0, inst.stdout + inst.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    where = _run([str(py), "-c", "import companion, sitl; print(companion.__file__); print(sitl.__file__)"], work,
                 env=env)
    assert where.returncode == 0, where.stderr
    assert all(str(env_dir) in line for line in where.stdout.split()), where.stdout  # the wheel, not the checkout
    companion = env_dir / "bin" / "companion"
    listed = _run([str(companion), "sim", "--list"], work, env=env)
    assert listed.returncode == 0, listed.stdout + listed.stderr
    assert "fig08_head_on" in listed.stdout and "sea_head_on_ship" in listed.stdout
    run = _run([str(companion), "sim", "fig08_head_on", "--duration", "20", "--no-log", "--quiet"], work, env=env)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "encounters:" in run.stdout
    check = _run([str(companion), "run", "--check", "--config", "rover"], work, env=env)
    assert check.returncode in (0, 2), check.stderr  # a bare name resolves into the package (or says why not)
