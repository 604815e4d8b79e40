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

The PettingZoo multi-controller environment ``pin_env/multi_pinning-v0`` lives in
:mod:`pin_env.envs.multi_pinning` (not imported here: PettingZoo is optional).
"""

from pin_env.envs.budget import PinningBudgetEnv
from pin_env.envs.common import DEFAULT_POOL_SIZE, DEFAULT_SCENARIO, ObservationLayout, PinningEnvBase
from pin_env.envs.continuous import PinningContinuousEnv
from pin_env.envs.pinning import PinningEnv

#: (id, entry point) of every registered environment.
ENV_IDS = (
    ("pin_env/Pinning-v0", "pin_env.envs.pinning:PinningEnv"),
    ("pin_env/PinningBudget-v0", "pin_env.envs.budget:PinningBudgetEnv"),
    ("pin_env/PinningContinuous-v0", "pin_env.envs.continuous:PinningContinuousEnv"),
)

__all__ = [
    "DEFAULT_POOL_SIZE",
    "DEFAULT_SCENARIO",
    "ENV_IDS",
    "ObservationLayout",
    "PinningBudgetEnv",
    "PinningContinuousEnv",
    "PinningEnv",
    "PinningEnvBase",
]
