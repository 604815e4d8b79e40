"""Generated bad and extreme input: a correct answer or a clear, documented exception — nothing else.

Documented exception types: :class:`pin_env.errors.ValidationError` for bad input and
:class:`pin_env.errors.PinEnvError` where double precision cannot resolve a result. Never a
NaN returned, an uncaught ``LinAlgError``, a hang over 10 s, or a traceback from the CLI.
The number of inputs tried is printed with ``pytest -s`` (see the ``tried`` counters).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pin_env.cli import main as cli_main
from pin_env.core.average import average_speeds_of
from pin_env.core.ranking import best_pinning_set, optimal_gain, rank_pinnings
from pin_env.core.speed import sync_speeds
from pin_env.core.system import SwitchedSystem
from pin_env.errors import AssumptionWarning, PinEnvError, ValidationError
from pin_env.scenarios import load_scenario, scenario_from_dict

DOCUMENTED = (ValidationError, PinEnvError)
TRIED: dict[str, int] = {}
FUZZ = settings(max_examples=2000, deadline=None, suppress_health_check=list(HealthCheck))


@contextlib.contextmanager
def time_limit(seconds: float = 10.0):
    """Fail (TimeoutError) if the block runs longer than ``seconds`` (a hang)."""

    def alarm(signum, frame):
        raise TimeoutError(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def count(name: str) -> None:
    TRIED[name] = TRIED.get(name, 0) + 1


def teardown_module(module):
    print("\ninputs tried:", TRIED, "total", sum(TRIED.values()))


HUGE_INTS = st.one_of(
    st.sampled_from([10**400, -(10**400), 10**5000, 2**1024, 2**63]), st.integers(min_value=2**1000, max_value=10**600)
)
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.sampled_from([0, -1, 1e-320, 1e308, -0.0, float("nan"), float("inf"), "1.0", "5"]),
    HUGE_INTS,
)
matrices = st.one_of(
    scalars,
    st.lists(scalars, max_size=4),
    st.lists(st.lists(st.one_of(st.floats(-1e6, 1e6), scalars), min_size=0, max_size=4), max_size=4),
    st.integers(1, 4).flatmap(
        lambda k: st.lists(st.lists(st.floats(-1e3, 1e3), min_size=k, max_size=k), min_size=k, max_size=k)
    ),
)
topologies = st.one_of(
    matrices,
    st.lists(matrices, max_size=3),
    st.integers(2, 4).flatmap(
        lambda N: st.lists(
            st.lists(
                st.lists(
                    st.one_of(st.floats(-2, 1e6), st.sampled_from([0.0, 0.0, 1.0, -1.0, float("nan")])),
                    min_size=N,
                    max_size=N,
                ),
                min_size=N,
                max_size=N,
            ),
            min_size=1,
            max_size=3,
        )
    ),
)
FIELDS = ["name", "A", "coupling", "r", "adjacency", "laplacians", "dwell", "period", "gains", "bogus"]


@st.composite
def mutated_scenarios(draw):
    data = json.loads(json.dumps(load_scenario("paper-system-1").to_dict()))
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(FIELDS))
        action = draw(st.sampled_from(["drop", "replace"]))
        if action == "drop":
            data.pop(key, None)
        elif key in ("adjacency", "laplacians"):
            data[key] = draw(topologies)
        elif key in ("A", "coupling"):
            data[key] = draw(matrices)
        else:
            data[key] = draw(st.one_of(scalars, st.lists(scalars, max_size=4)))
    return data


def _ok_result(value) -> None:
    arr = np.asarray(value, dtype=float)
    assert np.all(np.isfinite(arr)), f"non-finite result {value!r}"


@FUZZ
@given(mutated_scenarios())
def test_scenario_loader(data):
    count("scenario loader")
    with time_limit(), warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumptionWarning)
        try:
            sc = scenario_from_dict(data)
        except DOCUMENTED:
            return
        period = sc.period or 1.0
        try:
            _ok_result(rank_pinnings(sc.system, period, sc.gains).speeds)
        except DOCUMENTED:
            pass


PERIODS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e-9, 1e-6, 1e4, 1e6]),
    st.integers(-5, 5),
    st.none(),
    st.text(max_size=3),
)
GAINS = st.one_of(scalars, st.lists(st.one_of(st.floats(-1, 1e7), scalars), max_size=4))


@FUZZ
@given(
    st.sampled_from(["paper-system-1", "paper-threshold-example"]),
    PERIODS,
    GAINS,
    st.one_of(st.none(), st.lists(st.integers(-3, 6), max_size=4), scalars),
)
def test_core_functions(name, period, gains, nodes):
    count("core functions")
    system = load_scenario(name).system
    with time_limit():
        try:
            _ok_result(rank_pinnings(system, period, gains, nodes=nodes).speeds)
        except DOCUMENTED:
            pass
        try:
            _ok_result(sync_speeds(system, gains, period))
        except DOCUMENTED:
            pass


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    PERIODS,
    st.one_of(st.integers(-2, 6), scalars),
    st.one_of(scalars, st.floats(0, 1e4)),
    st.one_of(scalars, st.floats(0, 1e4)),
)
def test_set_and_gain_search(period, k, w_min, w_max):
    count("best set / optimal gain")
    system = load_scenario("paper-system-1").system
    with time_limit():
        try:
            res = best_pinning_set(system, period, k, gain=5.0)
            assert math.isfinite(res.speed)
        except DOCUMENTED:
            pass
        try:
            w, b = optimal_gain(system, 1, period, w_min, w_max, grid=5)
            assert math.isfinite(w) and math.isfinite(b)
        except DOCUMENTED:
            pass


ARG = st.one_of(
    st.sampled_from(
        [
            "rank",
            "paper-system-1",
            "paper-system-2",
            "--json",
            "--period",
            "--gain",
            "-1",
            "0",
            "nan",
            "inf",
            "1e308",
            "5",
            "--help-me",
            "",
            "x.json",
            "-",
            "1e-300",
            "1e-15",
            "1e-18",
            "1" + "0" * 400,
        ]
    ),
    st.text(max_size=6),
)


@FUZZ
@given(argv=st.lists(ARG, max_size=6))
def test_cli_never_tracebacks(argv, capsys):
    count("CLI")
    argv = [a for a in argv if a not in ("-h", "--help", "--version")]
    with time_limit():
        status = cli_main(argv)
    out = capsys.readouterr()
    assert status in (0, 2), status
    assert "Traceback" not in out.err
    if status == 2:
        assert len(out.err.strip().splitlines()) == 1, out.err
    elif "--json" in argv and out.out.strip():
        data = json.loads(out.out)
        assert all(math.isfinite(c["speed"]) for c in data["candidates"])


# --- environments ------------------------------------------------------------------------------

ENV_IDS = ["pin_env/Pinning-v0", "pin_env/PinningBudget-v0", "pin_env/PinningContinuous-v0"]
SPEC_KEYS = [
    "family",
    "num_nodes",
    "num_topologies",
    "edge_prob",
    "directed",
    "variation",
    "weights",
    "dwell",
    "period",
    "r",
    "A",
    "coupling",
    "gains",
    "ensure_spanning_tree",
    "max_attempts",
    "m",
    "k",
    "beta",
]
ENV_KWARGS = {
    "scenario": st.one_of(
        st.sampled_from(["paper-system-1", "nope", "", "paper-threshold-example"]),
        scalars,
        st.dictionaries(st.sampled_from(SPEC_KEYS), st.one_of(scalars, matrices), max_size=4).map(
            lambda d: {"family": d.pop("family", "erdos_renyi"), "num_nodes": 5, **d}
        ),
    ),
    "period": st.one_of(
        scalars,
        st.dictionaries(
            st.sampled_from(["uniform", "log_uniform", "x"]), st.lists(st.floats(-5, 50), max_size=3), max_size=2
        ),
    ),
    "gains": GAINS,
    "max_nodes": st.one_of(scalars, st.integers(-2, 30)),
    "pool_size": st.one_of(scalars, st.integers(-2, 8)),
    "observation_format": st.one_of(st.sampled_from(["flat", "dict", "graph"]), scalars),
    "spectral_features": scalars,
    "reward": st.one_of(st.sampled_from(["speed", "regret", "time"]), scalars),
    "gain_cost": scalars,
    "oracle_in_info": scalars,
    "render_mode": st.one_of(st.sampled_from(["ansi", "rgb_array", "human"]), scalars),
}


@st.composite
def env_kwargs(draw):
    keys = draw(st.lists(st.sampled_from(sorted(ENV_KWARGS)), unique=True, max_size=3))
    return {k: draw(ENV_KWARGS[k]) for k in keys}


@settings(max_examples=2000, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.sampled_from(ENV_IDS), env_kwargs())
def test_env_constructors(env_id, kwargs):
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    count("env constructors")
    if "scenario" in kwargs:
        kwargs.setdefault("pool_size", 0)
    # the class itself: gym.make handles render_mode on its own before the env sees it
    creator = load_env_creator(gym.spec(env_id).entry_point)
    with time_limit(), warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumptionWarning)
        try:
            env = creator(**kwargs)
        except DOCUMENTED:
            return
        try:
            obs, info = env.reset(seed=0)
            _, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert math.isfinite(reward) and np.isfinite(info["speed"])
        except DOCUMENTED:
            pass
        finally:
            env.close()


ACTIONS = st.one_of(
    scalars,
    st.lists(st.one_of(st.integers(-3, 12), st.floats(-2, 2), scalars), max_size=4),
    st.builds(lambda a: np.asarray(a), st.lists(st.integers(-3, 12), min_size=0, max_size=3)),
    st.builds(lambda a: np.asarray(a, dtype=np.float32), st.lists(st.floats(-3, 3, width=32), max_size=3)),
)


@settings(max_examples=2000, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.sampled_from(ENV_IDS), ACTIONS, st.integers(0, 3))
def test_env_step(env_id, action, seed):
    import gymnasium as gym

    count("env step")
    env = _ENVS.get(env_id)
    if env is None:
        env = _ENVS[env_id] = gym.make(env_id, scenario="paper-system-1").unwrapped
    env.reset(seed=seed)
    with time_limit():
        try:
            _, reward, terminated, truncated, info = env.step(action)
        except DOCUMENTED:
            return
    assert math.isfinite(reward) and np.isfinite(info["speed"])
    assert isinstance(terminated, bool) and truncated is False


_ENVS: dict = {}


# --- issue 18: hostile files, tiny and huge T, non-normal couplings, every subcommand ---------------------


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    """One folder for the hostile files, in pytest's temporary tree (a module-level mkdtemp left one per run)."""
    return tmp_path_factory.mktemp("fuzz")


@st.composite
def hostile_json(draw):
    """Scenario JSON text: deep nesting, duplicate keys, wrong JSON types, huge integer literals."""
    data = load_scenario("paper-system-1").to_dict()
    kind = draw(st.sampled_from(["deep", "duplicate", "types", "huge"]))
    key = draw(st.sampled_from(["A", "coupling", "r", "adjacency", "dwell", "period", "gains", "name"]))
    if kind == "deep":
        depth = draw(st.sampled_from([10, 1000, 100_000]))
        data[key] = "__VALUE__"
        literal = "[" * depth + "1" + "]" * depth
    elif kind == "duplicate":
        text = json.dumps(data)
        return text[:-1] + f', "{key}": ' + json.dumps(data.get(key, 1.0)) + "}"
    elif kind == "types":
        data[key] = draw(
            st.one_of(
                st.booleans(),
                st.text(max_size=4),
                st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
                st.lists(st.booleans(), max_size=3),
                st.just([[True, False], [False, True]]),
                st.just([[0.25, 0.25], [0.25, 0.25]]),
                st.just("1.0"),
                st.none(),
            )
        )
        return json.dumps(data)
    else:
        data[key] = draw(st.sampled_from(["__VALUE__", ["__VALUE__"], [["__VALUE__", 0.0], [0.0, 1.0]]]))
        literal = draw(st.sampled_from(["", "-"])) + "1" * draw(st.integers(19, 6000))
    return json.dumps(data).replace('"__VALUE__"', literal)


def _assert_one_line_or_success(status, out):
    assert status in (0, 2), status
    assert "Traceback" not in out.err
    if status == 2:
        assert len(out.err.strip().splitlines()) == 1, out.err


@settings(max_examples=600, deadline=None, suppress_health_check=list(HealthCheck))
@given(text=hostile_json())
def test_hostile_scenario_files(text, capsys, fuzz_dir):
    count("hostile JSON files")
    path = os.path.join(fuzz_dir, "scenario.json")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    with time_limit():
        status = cli_main(["rank", path, "--json"])
    out = capsys.readouterr()
    _assert_one_line_or_success(status, out)
    if status == 0:
        data = json.loads(out.out)
        assert all(math.isfinite(c["speed"]) for c in data["candidates"])


SUBCOMMAND_ARGS = st.lists(
    st.one_of(
        st.sampled_from(
            [
                "paper-system-1",
                "--periods",
                "1:2:3",
                "1:2:10000000000000",
                "1e-15:1e-9:3",
                "--log",
                "--node",
                "0",
                "1",
                "--samples",
                "10000000000000",
                "3",
                "--t-end",
                "1e5",
                "10",
                "--t-min",
                "1e-15",
                "--t-max",
                "1e4",
                "--period",
                "1e-18",
                "1e-320",
                "1" + "0" * 400,
                "--gain",
                "1e8",
                "--json",
                "--method",
                "ode",
            ]
        ),
        st.text(max_size=4),
    ),
    max_size=7,
)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(command=st.sampled_from(["sweep", "simulate", "threshold", "rank"]), argv=SUBCOMMAND_ARGS)
def test_every_subcommand_never_tracebacks(command, argv, capsys):
    count("CLI subcommands")
    argv = [a for a in argv if a not in ("-h", "--help", "--version")]
    with time_limit(30.0), warnings.catch_warnings():
        warnings.simplefilter("ignore", AssumptionWarning)
        status = cli_main([command, *argv])
    out = capsys.readouterr()
    _assert_one_line_or_success(status, out)
    assert "nan" not in out.out.lower().split()


SMALL_SYSTEMS = st.tuples(st.integers(0, 2**32 - 1), st.sampled_from([1, 2]), st.sampled_from(["I", "general"]))


def _random_system(seed: int, n: int, kind: str, nonnormal: float = 0.0, defect: float = 0.0) -> SwitchedSystem:
    rng = np.random.default_rng(seed)
    N = 3
    adj = [rng.uniform(0, 1, (N, N)) * (rng.random((N, N)) < 0.7) * (1 - np.eye(N)) for _ in range(2)]
    A = rng.normal(size=(n, n))
    if kind == "I" and not nonnormal:
        lam = np.eye(n)
    elif n == 2 and nonnormal:
        Q, _ = np.linalg.qr(rng.normal(size=(2, 2)))
        lam = Q @ np.array([[1.0, nonnormal], [0.0, 1.0 + defect]]) @ Q.T
    else:
        lam = rng.normal(size=(n, n)) + 2 * np.eye(n)
    return SwitchedSystem.from_adjacency(adj, A, lam, r=float(10 ** rng.uniform(-2, 2)), check_assumption=False)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(SMALL_SYSTEMS, st.floats(-15, 4))
def test_tiny_and_huge_periods(system_args, log_period):
    """Any T in [1e-15, 1e4]: b finite (or a documented error); for T <= 1e-10 it is the average system's b̄."""
    count("tiny and huge T")
    system = _random_system(*system_args)
    w = np.eye(3) * 5.0
    T = 10.0**log_period
    with time_limit():
        try:
            b = sync_speeds(system, w, T)
        except DOCUMENTED:
            return
    assert np.all(np.isfinite(b))
    if T <= 1e-10:
        bbar = average_speeds_of(system, w)
        scale = np.abs(bbar).max() + np.abs(system.A).max() + system.r + 5.0
        np.testing.assert_allclose(b, bbar, rtol=0, atol=1e-6 * scale)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 2**32 - 1), st.floats(0, 4), st.floats(-12, -2), st.floats(-3, 3), st.floats(-2, 5))
def test_non_normal_couplings(seed, log_nonnormal, log_defect, log_period, log_r):
    """Λ = Q [[1, c], [0, 1 + δ]] Q^T (Q a random rotation), c up to 1e4, δ down to 1e-12, r T up to 1e8:
    finite b or a documented error (values against mpmath: tests/test_extremes.py)."""
    count("non-normal couplings")
    system = _random_system(seed, 2, "general", nonnormal=10.0**log_nonnormal, defect=10.0**log_defect)
    system = SwitchedSystem(system.A, system.coupling, 10.0**log_r, system.laplacians, check_assumption=False)
    w = np.eye(3) * 5.0
    with time_limit():
        try:
            b = sync_speeds(system, w, 10.0**log_period)
        except DOCUMENTED:
            return
    assert np.all(np.isfinite(b))
