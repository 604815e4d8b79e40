"""Shared fixtures and helpers for the tests."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import settings

from pin_env.core.system import SwitchedSystem

settings.register_profile("ci", deadline=None, max_examples=60)
settings.load_profile("ci")


def random_system(
    rng: np.random.Generator, N: int = 5, n: int = 2, p: int = 3, identity_coupling: bool = False, density: float = 0.5
) -> SwitchedSystem:
    """A random directed, weighted switched system (Assumption 1 not enforced)."""
    adj = rng.uniform(0.2, 2.0, size=(p, N, N)) * (rng.random((p, N, N)) < density)
    adj[:, np.arange(N), np.arange(N)] = 0.0
    A = rng.normal(scale=0.5, size=(n, n))
    coupling = np.eye(n) if identity_coupling else rng.normal(size=(n, n)) + 1.5 * np.eye(n)
    dwell = rng.dirichlet(np.ones(p) * 2.0)
    dwell = dwell / dwell.sum()
    return SwitchedSystem.from_adjacency(
        list(adj), A, coupling, r=float(rng.uniform(0.5, 2.0)), dwell=dwell, check_assumption=False
    )


def brute_force_speed(system: SwitchedSystem, w: np.ndarray, period: float) -> float:
    """b from the paper's definition, written independently: expm of every segment, product, eigvals."""
    N, n = system.num_nodes, system.state_dim
    R = np.eye(N * n)
    for f, L in zip(system.dwell, system.laplacians):
        D = np.kron(np.eye(N), system.A) - np.kron(system.r * L + np.diag(w), system.coupling)
        R = scipy.linalg.expm(f * period * D) @ R
    return float(np.log(np.max(np.abs(np.linalg.eigvals(R)))) / period)


@pytest.fixture(autouse=True, scope="session")
def sb3_logdir(tmp_path_factory):
    """SB3's default logger folder inside pytest's temporary tree.

    A model's ``learn()`` with no ``tensorboard_log`` makes an empty ``$TMPDIR/SB3-<date>`` folder per call unless
    ``SB3_LOGDIR`` names one (``stable_baselines3.common.logger.configure``); the suite would leave hundreds behind.
    """
    mp = pytest.MonkeyPatch()
    mp.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3-logs")))
    yield
    mp.undo()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def one_torch_thread():
    """torch limited to one thread for the test (the 2-core machine runs two xdist workers); restored after.
    Skips the test where torch is not installed. Modules that train use it for every test through
    ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
