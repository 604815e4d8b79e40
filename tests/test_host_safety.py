"""The process pool in real host processes (issue 14): each case is a script run in its own process
group with a time limit, and fails on a hang, a non-zero exit, or any process left in the group.

The scenarios are large enough (N = 30 to 300) that ``n_jobs=2`` starts the pool wherever it is
allowed; the pools are small (2 workers) and every case takes a few seconds.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="process groups read from /proc")

ROOT = Path(__file__).resolve().parents[1]
#: Seconds a case may run before it counts as a hang.
TIME_LIMIT = 150
#: Seconds the workers of a finished case get to notice that their parent is gone.
GRACE = 5.0

SPEC_60 = (
    '{"family": "erdos_renyi", "num_nodes": 60, "edge_prob": 0.2, "num_topologies": 4, '
    '"period": 6.0, "gains": [1.0, 5.0, 10.0]}'
)


def group_members(pgid: int) -> list[str]:
    """``pid cmdline`` of every live process in process group ``pgid``."""
    members = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            fields = stat[stat.rindex(")") + 2 :].split()
            if int(fields[2]) != pgid or fields[0] == "Z":
                continue
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, ValueError):
            continue
        members.append(f"{entry.name} {cmd[:120]}")
    return members


def wait_group_empty(pgid: int) -> list[str]:
    deadline = time.monotonic() + GRACE
    while (left := group_members(pgid)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left


def start(args: list[str]) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )


def finish(proc: subprocess.Popen, timeout: float = TIME_LIMIT) -> tuple[int, str, str]:
    """Wait for the case (and for EOF on its pipes: an orphan holding them is a hang too); then the group
    must be empty. Kills the group and fails on a hang or on leftovers."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        left = group_members(proc.pid)
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(
            f"hang: still running after {timeout} s; processes in the group: {left}\n"
            f"stdout: {out.decode()[-2000:]}\nstderr: {err.decode()[-3000:]}"
        )
    left = wait_group_empty(proc.pid)
    if left:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"processes left in the group {GRACE} s after the case ended: {left}")
    return proc.returncode, out.decode(), err.decode()


def run_case(tmp_path: Path, code: str) -> str:
    script = tmp_path / "case.py"
    script.write_text(textwrap.dedent(code))
    rc, out, err = finish(start([sys.executable, str(script)]))
    assert rc == 0, f"exit status {rc}\nstdout: {out[-2000:]}\nstderr: {err[-4000:]}"
    return out


def test_gymnasium_async_vector_env_at_n60(tmp_path):
    """Async workers are daemonic: the pool would be refused there (before: AssertionError 'daemonic
    processes are not allowed to have children'); they compute serially, bit-identical to the parent's
    pool, which the forked workers do not inherit."""
    out = run_case(
        tmp_path,
        f"""
        import os
        import gymnasium as gym
        import numpy as np
        import pin_env
        from pin_env.core import parallel

        kwargs = dict(scenario={SPEC_60}, pool_size=4, n_jobs=2)
        sync = gym.make_vec("pin_env/Pinning-v0", num_envs=2, vectorization_mode="sync", **kwargs)
        sync.reset(seed=0)
        assert parallel.running_workers() == 2, "the parent's pool should be running"
        actions = np.array([[3, 1], [7, 2]])
        expected = sync.step(actions)[1]
        venv = gym.make_vec("pin_env/Pinning-v0", num_envs=2, vectorization_mode="async", **kwargs)
        venv.reset(seed=0)
        obs, reward, terminated, truncated, info = venv.step(actions)
        assert np.array_equal(reward, expected), (reward, expected)
        def in_my_group(pid):
            try:
                stat = open("/proc/" + pid + "/stat").read()
                return int(stat[stat.rindex(")") + 2:].split()[2]) == os.getpgrp() and \
                    b"worker_main" in open("/proc/" + pid + "/cmdline", "rb").read()
            except (OSError, ValueError):
                return False
        workers = [pid for pid in os.listdir("/proc") if pid.isdigit() and in_my_group(pid)]
        assert len(workers) == 2, ("only the parent's two workers; the daemonic ones start none", workers)
        venv.close()
        sync.close()
        print("ok", reward)
    """,
    )
    assert out.startswith("ok")


def test_fork_after_the_parent_used_the_pool(tmp_path):
    """A child forked after the parent's pool ran gets its own workers (before: it waited forever in
    Future.result on the copied pool); its workers exit when it does (os._exit, no atexit)."""
    out = run_case(
        tmp_path,
        f"""
        import os
        import numpy as np
        from pin_env.core import parallel
        from pin_env.core.ranking import rank_pinnings
        from pin_env.scenarios import generate_scenario

        sc = generate_scenario({SPEC_60}, np.random.default_rng(0))
        parent = rank_pinnings(sc.system, sc.period, sc.gains, n_jobs=2).speeds
        assert parallel.running_workers() == 2
        pid = os.fork()
        if pid == 0:
            assert parallel.running_workers() == 0
            child = rank_pinnings(sc.system, sc.period, sc.gains, n_jobs=2).speeds
            ok = np.array_equal(child, parent) and parallel.running_workers() == 2
            os._exit(0 if ok else 3)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0, status
        again = rank_pinnings(sc.system, sc.period, sc.gains, n_jobs=2).speeds   # the parent's pool still works
        assert np.array_equal(again, parent)
        assert np.array_equal(rank_pinnings(sc.system, sc.period, sc.gains, n_jobs=1).speeds, parent)
        print("ok")
    """,
    )
    assert out.startswith("ok")


def test_sb3_subproc_vec_env_budget_at_n30(tmp_path):
    """SB3's SubprocVecEnv workers are daemonic (before: the worker died, EOFError in the parent)."""
    out = run_case(
        tmp_path,
        """
        import gymnasium as gym
        import numpy as np
        import pin_env
        from stable_baselines3.common.vec_env import SubprocVecEnv

        SPEC = {"family": "erdos_renyi", "num_nodes": 30, "edge_prob": 0.2, "num_topologies": 4, "period": 6.0,
                "gains": [1.0, 5.0, 10.0]}

        def make():
            return gym.make("pin_env/PinningBudget-v0", scenario=SPEC, pool_size=4, k=2, n_jobs=2)

        if __name__ == "__main__":
            venv = SubprocVecEnv([make, make])
            venv.seed(0)
            venv.reset()
            for _ in range(3):
                obs, rewards, dones, infos = venv.step(np.array([1, 2]))
            venv.close()
            print("ok", rewards)
    """,
    )
    assert out.startswith("ok")


def test_supersuit_num_cpus_2_after_a_parent_reset(tmp_path):
    """SuperSuit's ProcConcatVec forks non-daemonic workers from a parent whose pool ran (before: reset hung;
    after close() 4 pool workers stayed orphaned, holding the parent's stdout, and close took ~10 s)."""
    out = run_case(
        tmp_path,
        f"""
        import numpy as np
        import supersuit as ss
        from pin_env.core import parallel
        from pin_env.envs.multi_pinning import parallel_env

        par = parallel_env({SPEC_60}, num_controllers=1, pool_size=4, n_jobs=2)
        par.reset(seed=0)
        assert parallel.running_workers() == 2
        venv = ss.pettingzoo_env_to_vec_env_v1(par)
        venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=2, base_class="stable_baselines3")
        obs = venv.reset()
        venv.step_async(np.array([3, 4]))
        venv.step_wait()
        venv.close()
        par.close()
        assert parallel.running_workers() == 0
        print("ok", obs.shape)
    """,
    )
    assert out.startswith("ok")


def big_rank(tmp_path: Path) -> subprocess.Popen:
    """A parallel `pin-env rank` of an N = 300 scenario (about 10 s of serial work), once both workers run."""
    import numpy as np

    from pin_env.scenarios import generate_scenario, save_scenario

    spec = {
        "family": "erdos_renyi",
        "num_nodes": 300,
        "edge_prob": 0.02,
        "num_topologies": 2,
        "period": 6.0,
        "gains": [5.0],
    }
    path = tmp_path / "n300.json"
    save_scenario(generate_scenario(spec, np.random.default_rng(0)), path)
    proc = start([sys.executable, "-m", "pin_env", "rank", str(path), "--jobs", "2"])
    deadline = time.monotonic() + 60
    while len(group_members(proc.pid)) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # until both workers run
    time.sleep(0.5)
    assert proc.poll() is None, "the ranking ended before the signal"
    assert len(group_members(proc.pid)) >= 3, group_members(proc.pid)
    return proc


def test_sigint_stops_a_parallel_rank(tmp_path):
    """Ctrl-C (SIGINT to the group) stops a parallel `pin-env rank`: status 130, one line, no traceback,
    no worker left (before: it kept computing, a second Ctrl-C printed a 42-line traceback)."""
    proc = big_rank(tmp_path)
    os.killpg(proc.pid, signal.SIGINT)
    rc, out, err = finish(proc, timeout=10)
    assert rc == 130, (rc, err)
    assert err == "pin-env: interrupted\n", err


def test_workers_die_with_a_killed_parent(tmp_path):
    """SIGKILL to the host alone (no atexit, no cleanup): its busy workers notice and exit."""
    proc = big_rank(tmp_path)
    proc.kill()
    rc, _, _ = finish(proc, timeout=10)
    assert rc == -signal.SIGKILL


def test_busy_workers_exit_when_their_host_is_killed(tmp_path):
    """Workers in the middle of a 60 s task exit within their parent-watch period once the host is
    SIGKILLed: nothing else (pipe EOF, atexit) could stop them in time."""
    script = tmp_path / "case.py"
    script.write_text(
        "import time\nfrom pin_env.core import parallel\nparallel.map_tasks(time.sleep, [(60,), (60,)], 2)\n"
    )
    proc = start([sys.executable, str(script)])
    deadline = time.monotonic() + 60
    while len(group_members(proc.pid)) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # both workers are asleep in their task
    assert len(group_members(proc.pid)) == 3, group_members(proc.pid)
    proc.kill()
    rc, _, _ = finish(proc, timeout=10)
    assert rc == -signal.SIGKILL
