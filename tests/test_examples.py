"""The examples/ scripts and the README's scenario YAML: run as a user would run them."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

REPO = Path(__file__).resolve().parents[1]


def _run(script: str, *args, cwd: Path, timeout: float = 300) -> str:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run([sys.executable, str(REPO / "examples" / script), *args], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def readme_scenarios() -> list[str]:
    text = (REPO / "README.md").read_text()
    return re.findall(r"<!-- flown by tests/test_examples.py::test_readme_scenarios_fly -->\n"
                      r"```yaml\n(.*?)```", text, re.S)


def test_readme_scenarios_fly(tmp_path):
    blocks = readme_scenarios()
    assert len(blocks) == 2
    for i, block in enumerate(blocks):
        path = tmp_path / f"readme_{i}.yaml"
        path.write_text(block)
        scenario = load_scenario(path)
        result = fly(scenario, make_controller("st-mpc", scenario))
        assert result.success, (scenario.kind, result.failure_reason)
        if scenario.kind == "aperture":
            assert result.t_pass is not None


@pytest.mark.slow
def test_compare_controllers(tmp_path):
    out = _run("compare_controllers.py", "--scenario", "aperture", cwd=tmp_path)
    lines = [ln.split() for ln in out.splitlines()[2:]]
    assert [ln[0] for ln in lines] == ["mpc", "st-mpc"]
    assert all(ln[1] in ("True", "False") for ln in lines)


@pytest.mark.slow
def test_custom_scenario(tmp_path):
    out = _run("custom_scenario.py", str(tmp_path), cwd=tmp_path)
    assert "success True" in out and (tmp_path / "my_square.yaml").is_file()


def test_plot_campaign(tmp_path):
    pytest.importorskip("matplotlib")
    out = _run("plot_campaign.py", str(REPO / "docs/results/aperture-N25-Qv0.05"),
               str(tmp_path / "fig.png"), cwd=tmp_path)
    assert "from 1800 runs" in out
    assert (tmp_path / "fig.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_serve_against_sitl(tmp_path):
    out = _run("serve_against_sitl.py", "--duration", "1.5", "--out", str(tmp_path),
               cwd=tmp_path)
    assert "service: exit 0" in out and "modes ['nominal']" in out
