"""The pin-env command line: rank and error handling."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pin_env.cli import main
from pin_env.scenarios import load_scenario, save_scenario

ROOT = Path(__file__).resolve().parents[1]


def run_cli(capsys, *argv):
    status = main(list(argv))
    out = capsys.readouterr()
    return status, out.out, out.err


def test_rank_json_by_name_and_by_path(capsys, tmp_path):
    status, out, _ = run_cli(capsys, "rank", "paper-system-1", "--json")
    assert status == 0
    data = json.loads(out)
    speeds = [c["speed"] for c in data["candidates"]]
    assert data["period"] == 6.0
    assert speeds[1] < speeds[3] < speeds[2] < 0 < speeds[0]
    assert data["best"]["nodes"] == [1] and data["best"]["gains"] == [5.0]
    assert [c["synchronizes"] for c in data["candidates"]] == [False, True, True, True]
    path = tmp_path / "s1.json"
    save_scenario(load_scenario("paper-system-1"), path)
    status, out2, _ = run_cli(capsys, "rank", str(path), "--json")
    assert status == 0 and json.loads(out2) == data


def test_rank_table_and_gain_grid(capsys):
    status, out, _ = run_cli(capsys, "rank", "paper-system-1", "--gain", "1", "--gain", "5", "--period", "3")
    assert status == 0
    assert "best: node" in out and "T = 3" in out
    assert len([line for line in out.splitlines() if line.strip().startswith(("0 ", "1 ", "2 ", "3 "))]) == 8


def test_rank_speed_is_finite_where_rho_underflows(capsys):
    status, out, _ = run_cli(capsys, "rank", "paper-system-1", "--json", "--period", "20000", "--gain", "1e6")
    assert status == 0
    data = json.loads(out)  # strict JSON: a NaN or Infinity speed would still parse, so check explicitly
    for c in data["candidates"]:
        assert isinstance(c["speed"], float) and abs(c["speed"]) < 1e300


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["rank", "no-such-scenario"], "scenario"),
        (["rank", "paper-system-1", "--period", "-1"], "period"),
        (["rank", "paper-system-1", "--period", "abc"], "--period"),
        (["rank", "paper-system-1", "--gain", "-5"], "gains"),
        (["rank"], "SCENARIO"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv, needle):
    status, out, err = run_cli(capsys, *argv)
    assert status == 2
    assert len(err.strip().splitlines()) == 1 and needle in err
    assert "Traceback" not in err


def test_bad_file_exits_2(capsys, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"A": [[1]], "coupling": [[1]], "r": 1, "adjacency": [[[0, -1], [0, 0]]]}')
    status, _, err = run_cli(capsys, "rank", str(bad))
    assert status == 2 and "adjacency[0][0][1]" in err


def test_python_dash_m_entry_point():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "pin_env", "rank", "paper-system-1", "--json"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["best"]["nodes"] == [1]
    proc = subprocess.run(
        [sys.executable, "-m", "pin_env", "rank", "nope"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1


def test_a_closed_pipe_stops_quietly():
    # `pin-env rank ... | head -1`: the reader has gone; no "Broken pipe" error line, no traceback
    import os
    import subprocess
    import sys

    read, write = os.pipe()
    os.close(read)  # every write to the pipe now fails with EPIPE
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "pin_env", "rank", "paper-system-1"],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write)
    assert proc.returncode == 1
    assert proc.stderr == ""
