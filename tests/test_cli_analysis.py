"""The threshold, sweep and simulate commands; the figures they write."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pin_env.cli import main

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run_cli(capsys, *argv):
    status = main(list(argv))
    out = capsys.readouterr()
    return status, out.out, out.err


def test_threshold_json_shape_on_the_threshold_example(capsys):
    status, out, err = run_cli(capsys, "threshold", "paper-threshold-example", "--json")
    assert status == 0 and err == ""
    data = json.loads(out)
    for key in ("average_speeds", "average_best", "threshold_estimate", "switch_periods"):
        assert key in data
    assert len(data["average_speeds"]) == 4 and all(isinstance(b, float) for b in data["average_speeds"])
    assert int(np.argmin(data["average_speeds"])) == 2
    assert data["average_best"] == {"nodes": [2], "gains": [5.0]}
    assert 3.80e-4 < data["threshold_estimate"] < 3.95e-4
    first = data["switch_periods"][0]
    assert set(first) == {"period", "from", "to"}
    assert first["from"] == {"nodes": [2], "gains": [5.0]} and first["to"] == {"nodes": [1], "gains": [5.0]}
    assert first["period"] == pytest.approx(1.557, abs=1e-3)
    periods = [s["period"] for s in data["switch_periods"]]
    assert periods == sorted(periods) and all(data["t_min"] <= T <= data["t_max"] for T in periods)


def test_threshold_text_and_options(capsys):
    status, out, _ = run_cli(capsys, "threshold", "paper-threshold-example", "--t-max", "2")
    assert status == 0
    assert "T0 = 0.0003865" in out and "T = 1.556698: node 2 (w = 5) -> node 1 (w = 5)" in out
    status, out, _ = run_cli(capsys, "threshold", "paper-system-1", "--variant", "remark", "--json")
    assert status == 0 and json.loads(out)["variant"] == "remark"


def test_sweep_table_csv_and_plot(capsys, tmp_path):
    status, out, _ = run_cli(capsys, "sweep", "paper-system-1", "--periods", "0.1:10:5", "--log")
    assert status == 0
    rows = out.splitlines()
    assert rows[0].split()[:2] == ["period", "b_node0_gain5"] and len(rows) == 6
    assert rows[-1].split()[0] == "10" and rows[-1].split()[-1] == "1"
    csv_path, png = tmp_path / "s.csv", tmp_path / "s.png"
    status, out, _ = run_cli(
        capsys, "sweep", "paper-threshold-example", "--periods", "0.5:3:40", "--csv", str(csv_path), "--plot", str(png)
    )
    assert status == 0 and "wrote" in out
    lines = csv_path.read_text().splitlines()
    assert len(lines) == 41 and lines[0].startswith("period,b_node0_gain5")
    assert png.read_bytes()[:8] == PNG_MAGIC


def test_simulate_text_csv_and_plot(capsys, tmp_path):
    csv_path, svg = tmp_path / "e.csv", tmp_path / "e.svg"
    status, out, _ = run_cli(
        capsys,
        "simulate",
        "paper-system-1",
        "--node",
        "1",
        "--t-end",
        "120",
        "--samples",
        "121",
        "--csv",
        str(csv_path),
        "--plot",
        str(svg),
    )
    assert status == 0
    assert "b = ln rho(R)/T = -0.142997" in out
    lines = csv_path.read_text().splitlines()
    assert len(lines) == 122 and lines[0].startswith("t,norm_node0")
    assert b"<svg" in svg.read_bytes()[:400]


def test_error_norm_panels_and_svg(tmp_path):
    from pin_env.core import Pinning, simulate_errors
    from pin_env.plots import plot_error_norms, save_figure
    from pin_env.scenarios import load_scenario

    system = load_scenario("paper-system-1").system
    trajs = [simulate_errors(system, Pinning.single(i, 5.0), 6.0, np.linspace(0, 30, 61)) for i in range(4)]
    fig = plot_error_norms(trajs, speeds=[0.1, -0.1, -0.2, -0.3])
    assert len([ax for ax in fig.axes if ax.get_visible()]) == 4
    written = save_figure(fig, tmp_path / "errors", formats=("png", "svg"))
    assert [p.suffix for p in written] == [".png", ".svg"] and all(p.stat().st_size > 0 for p in written)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["threshold", "no-such-scenario"], "scenario"),
        (["threshold", "paper-system-1", "--t-max", "-1"], "--t-max"),
        (["threshold", "paper-system-1", "--t-min", "3", "--t-max", "2"], "--t-min"),
        (["threshold", "paper-threshold-example", "--variant", "remark"], "coupling"),
        (["sweep", "paper-system-1"], "--periods"),
        (["sweep", "paper-system-1", "--periods", "0.1:10"], "--periods"),
        (["sweep", "paper-system-1", "--periods", "a:b:c"], "--periods"),
        (["sweep", "paper-system-1", "--periods", "0:1:4", "--log"], "start"),
        (["sweep", "paper-system-1", "--periods", "0.1:1:4", "--plot", "x.txt"], "--plot"),
        (["simulate", "paper-system-1"], "--node"),
        (["simulate", "paper-system-1", "--node", "9"], "--node"),
        (["simulate", "paper-system-1", "--node", "1", "--t-end", "0"], "--t-end"),
        (["simulate", "paper-system-1", "--node", "1", "--gain", "-2"], "gains"),
        (["simulate", "paper-system-1", "--node", "1", "--samples", "1"], "--samples"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv, needle):
    status, out, err = run_cli(capsys, *argv)
    assert status == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and needle in err and "Traceback" not in err


def test_threshold_as_a_subprocess():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "pin_env", "threshold", "paper-threshold-example", "--json"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["average_best"]["nodes"] == [2]
