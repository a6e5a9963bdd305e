"""`eyefuse demo --nodes`: the demo's rig as five processes gives the in-process demo's
result bit for bit (same images, same commands), and its recording replays exactly."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("mujoco")
pytest.importorskip("zenoh")

from eyefuse.cli import main
from eyefuse.nodes.replay import replay
from eyefuse.scene.config import load_demo_config
from eyefuse.scene.procedure import run_peg_in_hole

pytestmark = pytest.mark.scene


def _logs(logs: Path, tail: int = 4000) -> str:
    """The end of every node's log."""
    return "\n".join(
        f"--- {p.name}\n{p.read_text(errors='replace')[-tail:]}" for p in sorted(logs.glob("*.log"))
    )


def test_the_rig_as_processes_ends_where_the_in_process_demo_ends(tmp_path: Path) -> None:
    seed = 3
    code = main(["demo", "--nodes", "--seed", str(seed), "--out", str(tmp_path)])
    assert code == 0, _logs(tmp_path / "logs")  # CI keeps no tmp dir: the logs in the report
    summary = json.loads((tmp_path / "summary.json").read_text())
    local = run_peg_in_hole(load_demo_config(None), np.random.default_rng(seed))
    assert summary["status"] == local.status.name
    assert summary["iterations"] == local.iterations
    assert summary["inserted"] and local.inserted
    # the issue asks for 0.1 mm; the rig renders the same images, so it is exact
    assert summary["end_offset_mm"] == local.end_offset_mm.tolist()
    assert summary["residual_mm"] == local.residual_mm
    report = replay(tmp_path / "rig.mcap")
    assert report.equal, report.text()
    logs = sorted(p.name for p in (tmp_path / "logs").iterdir())
    assert logs == ["cam0.log", "cam1.log", "cam2.log", "robot.log", "servo.log"]
