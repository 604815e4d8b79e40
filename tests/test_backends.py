"""The backend layer (pin_env.core.backends): serial, local processes and a small local Ray.

One local Ray (2 CPUs, no dashboard) per test module, shared by the in-process tests;
the command-line tests start their own Ray in a subprocess of their own session (and
check that none of its processes outlive the command).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from process_marks import marked_processes, wait_gone

from pin_env.cli import main
from pin_env.core.backends import ProcessBackend, RayBackend, SerialBackend, make_backend, shard_ranges
from pin_env.core.ranking import rank_pinnings
from pin_env.core.sweep import speed_sweep
from pin_env.errors import PinEnvError
from pin_env.evaluation import harness, loaders, suites
from pin_env.labels import label_scenarios
from pin_env.scenarios import load_scenario

ray = pytest.importorskip("ray")  # the "ray" extra (installed by scripts/setup.sh, so never skipped in CI)

ROOT = Path(__file__).resolve().parents[1]
SPEC = {
    "family": "erdos_renyi",
    "num_nodes": [4, 7],
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}
FAST = ["oracle", "out_degree", "pagerank", "random"]


@pytest.fixture(scope="module")
def on_ray():
    backend = RayBackend(num_cpus=2)
    assert backend.started
    # the helpers below travel by value (Ray's workers cannot import this test module by name)
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        yield backend
    finally:
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
        backend.close()
    assert not ray.is_initialized()


def backends(on_ray):
    return [SerialBackend(), ProcessBackend(2), on_ray]


def test_shard_ranges_cover_the_items_in_order():
    for count in (1, 2, 7, 100):
        for shards in (1, 3, 8, 200):
            ranges = shard_ranges(count, shards)
            assert [i for a, b in ranges for i in range(a, b)] == list(range(count))
            assert len(ranges) == min(count, shards) and all(b > a for a, b in ranges)


def test_rank_is_bit_identical_on_every_backend_and_shard_count(on_ray):
    sc = load_scenario("paper-system-1")
    serial = rank_pinnings(sc.system, 6.0, [1.0, 5.0, 10.0])
    for backend in backends(on_ray):
        for shards in (1, 5, 12):
            got = rank_pinnings(sc.system, 6.0, [1.0, 5.0, 10.0], backend=backend, shards=shards)
            np.testing.assert_array_equal(got.log_radius, serial.log_radius, err_msg=f"{backend.name} {shards}")
    assert rank_pinnings(sc.system, 6.0, [1.0, 5.0, 10.0], backend="ray").best == serial.best  # by name: borrows


def test_sweep_is_bit_identical_on_every_backend_and_shard_count(on_ray):
    sc = load_scenario("paper-system-1")
    periods = np.geomspace(0.05, 20.0, 37)
    serial = speed_sweep(sc.system, periods, [1.0, 5.0])
    for backend in backends(on_ray):
        for shards in (1, 4, 37):
            got = speed_sweep(sc.system, periods, [1.0, 5.0], backend=backend, shards=shards)
            np.testing.assert_array_equal(got.log_radius, serial.log_radius, err_msg=f"{backend.name} {shards}")


def test_label_is_bit_identical_on_every_backend_and_shard_count(on_ray):
    serial = label_scenarios(SPEC, 30, seed=4)
    for backend in backends(on_ray):
        for shards in (1, 4, 30):
            got = label_scenarios(SPEC, 30, seed=4, backend=backend, shards=shards)
            assert got.keys() == serial.keys()
            for key, value in serial.items():
                np.testing.assert_array_equal(got[key], value, err_msg=f"{backend.name} {shards} {key}")


def test_evaluate_is_identical_on_every_backend_and_shard_count(on_ray):
    suite = suites.make_suite("directed-erdos-renyi-10", count=5)
    strip = lambda res: [repr({k: v for k, v in r.items() if k != "time_ms"}) for r in res.records]
    serial = harness.evaluate_agents(loaders.build_agents(FAST), suite)
    for backend in backends(on_ray):
        for shards in (1, 3, 5):
            got = harness.evaluate_agents(loaders.build_agents(FAST), suite, backend=backend, shards=shards)
            assert strip(got) == strip(serial), (backend.name, shards)
            assert got.table(timing=False) == serial.table(timing=False)


def flaky(marker: str, value: int) -> int:
    """Fails the first time (no marker file yet), succeeds the second."""
    path = Path(marker)
    if not path.exists():
        path.write_text("failed once")
        raise RuntimeError("first attempt fails")
    return value * 10


def broken_or_not(fail: bool, value: int, log: str) -> int:
    """Fails every time if ``fail`` (logging each attempt to ``log``)."""
    if not fail:
        return value
    with open(log, "a") as f:
        f.write("attempt\n")
    raise ValueError(f"bad shard {value}")


def test_a_failed_task_is_retried_once_then_named(on_ray, tmp_path):
    assert on_ray.map(flaky, [(str(tmp_path / "a"), 1), (str(tmp_path / "b"), 2)]) == [10, 20]
    log = str(tmp_path / "attempts")
    with pytest.raises(PinEnvError, match=r"Ray task 1 of 2 \(broken_or_not\) failed twice: ValueError: bad shard 7"):
        on_ray.map(broken_or_not, [(False, 1, log), (True, 7, log)])
    assert Path(log).read_text().count("attempt") == 2, "tried once, retried once"
    assert ray.is_initialized(), "the backend that started Ray stays usable after a failed task"


def test_progress_reports_each_finished_task(on_ray):
    for backend in backends(on_ray):
        done: list[int] = []
        assert backend.map(pow, [(2, k) for k in range(6)], on_done=lambda d=done: d.append(1)) == [
            2**k for k in range(6)
        ]
        assert len(done) == 6, backend.name


def test_ray_is_not_imported_by_pin_env():
    code = (
        "import sys, pin_env, pin_env.core.backends, pin_env.cli; pin_env.cli.build_parser(); "
        "print('ray' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.stdout.strip() == "False", out.stderr


def test_missing_ray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(PinEnvError, match=r"pip install 'pin-env\[ray\]'"):
        make_backend("ray")


def test_unreachable_address_is_one_line_and_status_2(capsys):
    assert main(["rank", "paper-system-1", "--backend", "ray", "--ray-address", "127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--ray-address '127.0.0.1:1'" in err[0], err
    assert main(["rank", "paper-system-1", "--backend", "ray", "--ray-address", "nonsense"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err
    assert main(["rank", "paper-system-1", "--ray-address", "127.0.0.1:6379"]) == 2
    assert "needs --backend ray" in capsys.readouterr().err


# --- the command line, in a subprocess that starts its own Ray ----------------------------------
def _cli(args: list[str], mark: str, temp: str) -> subprocess.Popen:
    env = dict(os.environ, PIN_ENV_TEST_MARK=mark, RAY_TMPDIR=temp, PYTHONPATH=str(ROOT))
    env.pop("RAY_ADDRESS", None)
    return subprocess.Popen(
        [sys.executable, "-m", "pin_env", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
        start_new_session=True,
    )


@pytest.fixture
def ray_tmpdir():
    """A short RAY_TMPDIR (Ray's socket paths are limited in length), removed afterwards (it was left in /tmp)."""
    temp = tempfile.mkdtemp(prefix="r", dir="/tmp")
    yield temp
    shutil.rmtree(temp, ignore_errors=True)


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


@pytest.mark.slow
def test_cli_on_ray_matches_serial_and_leaves_no_ray_process(ray_tmpdir):
    args = ["rank", "paper-system-1", "--period", "6", "--gain", "1", "--gain", "5", "--json"]
    mark, temp = uuid.uuid4().hex, ray_tmpdir
    proc = _cli([*args, "--backend", "ray", "--jobs", "1", "--no-progress"], mark, temp)
    try:
        out, err = proc.communicate(timeout=180)
    finally:
        _kill_group(proc)
    assert proc.returncode == 0, err
    serial = subprocess.run(
        [sys.executable, "-m", "pin_env", *args], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert out == serial.stdout
    assert wait_gone(mark) == [], "Ray processes outlived the command that started them"


@pytest.mark.slow
def test_ctrl_c_cancels_the_tasks_and_stops_the_ray_the_command_started(ray_tmpdir):
    mark, temp = uuid.uuid4().hex, ray_tmpdir
    gains = [x for g in range(1, 9) for x in ("--gain", str(g))]  # about 90 s of work: interrupted early
    proc = _cli(
        [
            "sweep",
            "paper-system-1",
            "--periods",
            "0.1:10:100000",
            *gains,
            "--backend",
            "ray",
            "--jobs",
            "2",
            "--no-progress",
        ],
        mark,
        temp,
    )
    try:
        deadline = time.monotonic() + 120
        tasks = []
        while time.monotonic() < deadline and proc.poll() is None and not tasks:
            tasks = [p for p in marked_processes(mark) if _cmdline(p).startswith("ray::run_task")]
            time.sleep(0.2)
        assert tasks, "no Ray task started"
        os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the command's process group
        out, err = proc.communicate(timeout=60)
    finally:
        _kill_group(proc)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "pin-env: interrupted"
    assert wait_gone(mark) == [], "Ray processes outlived the interrupted command"


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""
