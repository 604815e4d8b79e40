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
import signal
import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pin_env.cli import main as cli_main
from pin_env.core.ranking import best_pinning_set, optimal_gain, rank_pinnings
from pin_env.core.speed import sync_speeds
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


scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5), st.sampled_from([0, -1, 1e-320, 1e308, -0.0, float("nan"), float("inf")]))
matrices = st.one_of(
    scalars,
    st.lists(scalars, max_size=4),
    st.lists(st.lists(st.one_of(st.floats(-1e6, 1e6), scalars), min_size=0, max_size=4), max_size=4),
    st.integers(1, 4).flatmap(lambda k: st.lists(st.lists(st.floats(-1e3, 1e3), min_size=k, max_size=k),
                                                 min_size=k, max_size=k)))
topologies = st.one_of(
    matrices, st.lists(matrices, max_size=3),
    st.integers(2, 4).flatmap(lambda N: st.lists(
        st.lists(st.lists(st.one_of(st.floats(-2, 1e6), st.sampled_from([0.0, 0.0, 1.0, -1.0, float("nan")])),
                          min_size=N, max_size=N), min_size=N, max_size=N), min_size=1, max_size=3)))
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


PERIODS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e-9, 1e-6, 1e4, 1e6]),
                    st.integers(-5, 5), st.none(), st.text(max_size=3))
GAINS = st.one_of(scalars, st.lists(st.one_of(st.floats(-1, 1e7), scalars), max_size=4))


@FUZZ
@given(st.sampled_from(["paper-system-1", "paper-threshold-example"]), PERIODS, GAINS,
       st.one_of(st.none(), st.lists(st.integers(-3, 6), max_size=4), scalars))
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
@given(PERIODS, st.one_of(st.integers(-2, 6), scalars), st.one_of(scalars, st.floats(0, 1e4)),
       st.one_of(scalars, st.floats(0, 1e4)))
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


ARG = st.one_of(st.sampled_from(["rank", "paper-system-1", "paper-system-2", "--json", "--period", "--gain",
                                 "-1", "0", "nan", "inf", "1e308", "5", "--help-me", "", "x.json", "-", "1e-300"]),
                st.text(max_size=6))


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
SPEC_KEYS = ["family", "num_nodes", "num_topologies", "edge_prob", "directed", "variation", "weights", "dwell",
             "period", "r", "A", "coupling", "gains", "ensure_spanning_tree", "max_attempts", "m", "k", "beta"]
ENV_KWARGS = {
    "scenario": st.one_of(st.sampled_from(["paper-system-1", "nope", "", "paper-threshold-example"]), scalars,
                          st.dictionaries(st.sampled_from(SPEC_KEYS), st.one_of(scalars, matrices), max_size=4)
                          .map(lambda d: {"family": d.pop("family", "erdos_renyi"), "num_nodes": 5, **d})),
    "period": st.one_of(scalars, st.dictionaries(st.sampled_from(["uniform", "log_uniform", "x"]),
                                                 st.lists(st.floats(-5, 50), max_size=3), max_size=2)),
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
    scalars, st.lists(st.one_of(st.integers(-3, 12), st.floats(-2, 2), scalars), max_size=4),
    st.builds(lambda a: np.asarray(a), st.lists(st.integers(-3, 12), min_size=0, max_size=3)),
    st.builds(lambda a: np.asarray(a, dtype=np.float32), st.lists(st.floats(-3, 3, width=32), max_size=3)))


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
