"""The trainer's examples run: the Python script, and the plugin package really installed."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _run(args: list[str], cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    result = subprocess.run(
        args, cwd=cwd, env=env, capture_output=True, text=True, check=False, timeout=600
    )
    assert result.returncode == 0, result.stderr
    return result


def test_train_ravdn_script(tmp_path) -> None:
    result = _run([sys.executable, str(EXAMPLES / "train_ravdn.py"), "4"], cwd=tmp_path)
    lines = result.stdout.splitlines()
    assert [line.split(":")[0] for line in lines] == ["red", "blue"]
    summary = json.loads((tmp_path / "runs" / "example_ravdn" / "summary.json").read_text())
    assert summary["graph"] == "b"
    assert summary["episodes"] == 4


@pytest.mark.slow  # a real pip install and four fresh processes (entry points: test_registry)
def test_plugin_package_installs_and_is_used_by_name(tmp_path) -> None:
    site = tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site)]
    if importlib.util.find_spec("setuptools") is not None:
        pip.append("--no-build-isolation")  # no download needed for the build backend
    _run([*pip, str(EXAMPLES / "plugin_package")], cwd=tmp_path)
    env = {**os.environ, "PYTHONPATH": str(site)}
    relnet = [sys.executable, "-m", "relnet_marl.cli"]
    listed = _run([*relnet, "graphs", "list"], cwd=tmp_path, env=env).stdout
    assert "half_blue  red=1, blue=1.5" in listed
    out = tmp_path / "run"
    train = ["train", "--graph", "half_blue", "--mixer", "weighted_vdn", "--episodes", "3"]
    train += ["--set", "network.kind=dueling"]
    _run(
        [*relnet, *train, "--seeds", "2", "--out", str(out), "--no-progress"], cwd=tmp_path, env=env
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["graph"] == "half_blue"
    assert summary["mixer"] == "weighted_vdn"
    assert summary["weights"] == {"red": 1.0, "blue": 1.5}
    assert json.loads((out / "config.json").read_text())["network"]["kind"] == "dueling"
    grid = tmp_path / "grid"
    train = ["train", "--env", "narrow_grid", "--graph", "half_blue", "--seeds", "2"]
    _run([*relnet, *train, "--out", str(grid), "--no-progress"], cwd=tmp_path, env=env)
    summary = json.loads((grid / "summary.json").read_text())
    assert (summary["env"], summary["episodes"]) == ("narrow_grid", 600)  # the entry's budget
    solve = ["solve", "--env", "narrow_grid", "--graph", "half_blue", "--json"]
    optimum = _run([*relnet, *solve], cwd=tmp_path, env=env)
    (best,) = json.loads(optimum.stdout)["outcomes"]
    assert {a: s["per_seed"] for a, s in summary["final"].items()} == {
        a: [v, v] for a, v in best.items()
    }
