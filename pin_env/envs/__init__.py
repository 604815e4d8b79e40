"""Gymnasium environments for pinning-node selection (registered when :mod:`pin_env` is imported).

=================================  ==============================================  ============================
ID                                 class                                           action
=================================  ==============================================  ============================
``pin_env/Pinning-v0``             :class:`~pin_env.envs.pinning.PinningEnv`        node and gain index
``pin_env/PinningBudget-v0``       :class:`~pin_env.envs.budget.PinningBudgetEnv`   k nodes, one per step
``pin_env/PinningContinuous-v0``   :class:`~pin_env.envs.continuous.PinningContinuousEnv`  Box(-1, 1, (2,))
=================================  ==============================================  ============================

From another project use ``gym.make("pin_env:pin_env/Pinning-v0", ...)``: the part
before the colon is imported first, which registers the IDs.

Every environment is composed of the same small parts, none of which does linear algebra: a scenario
source and pool (:mod:`pin_env.envs.pool`), the observation layout (:mod:`pin_env.envs.layout`), an
action codec (:mod:`pin_env.envs.actions`) and the rendering (:mod:`pin_env.envs.render`);
:mod:`pin_env.envs.common` has the shared arguments and the Gymnasium base class. The ids are
:data:`pin_env.registry.ENV_IDS`.

The PettingZoo multi-controller environment ``pin_env/multi_pinning-v0`` lives in
:mod:`pin_env.envs.multi_pinning` (not imported here: PettingZoo is optional).
"""

from pin_env.envs.actions import ContinuousActions, GridActions
from pin_env.envs.budget import PinningBudgetEnv
from pin_env.envs.common import EnvOptions, PinningEnvBase
from pin_env.envs.continuous import PinningContinuousEnv
from pin_env.envs.layout import FeatureLayout, ObservationLayout
from pin_env.envs.pinning import PinningEnv
from pin_env.envs.pool import DEFAULT_POOL_SIZE, DEFAULT_SCENARIO, ScenarioPool, ScenarioSource
from pin_env.registry import ENV_IDS

__all__ = [
    "DEFAULT_POOL_SIZE",
    "DEFAULT_SCENARIO",
    "ENV_IDS",
    "ContinuousActions",
    "EnvOptions",
    "FeatureLayout",
    "GridActions",
    "ObservationLayout",
    "PinningBudgetEnv",
    "PinningContinuousEnv",
    "PinningEnv",
    "PinningEnvBase",
    "ScenarioPool",
    "ScenarioSource",
]
