"""Learned pinning policies: a graph network over the switching sequence (torch, the ``train`` extra).

``import pin_env.policies`` needs only NumPy; the network lives in :mod:`pin_env.policies.network`
and is imported (with torch) on first use:

* :mod:`pin_env.policies.batch` (NumPy): a scenario as a padded batch of raw inputs — every topology's
  weighted adjacency in switching order, the dwell fractions, T, r, eigenvalues of A and Λ, the gain grid —
  with node, topology and gain masks; from a :class:`~pin_env.core.system.SwitchedSystem` or from an
  environment's ``observation_format="dict"`` observation.
* :mod:`pin_env.policies.network` (torch): :class:`~pin_env.policies.network.SwitchingGraphNet`, a score
  for every (node, gain) candidate; equivariant under node permutations, any N, any p, any gain grid.
* :mod:`pin_env.policies.agent`: :class:`~pin_env.policies.agent.GraphPolicyAgent`, a saved network as
  an :class:`agents`-style agent (``select``, ``select_set``) and :func:`~pin_env.policies.agent.load_model`.
"""

from pin_env.policies.batch import ScenarioBatch, batch_from_records, batch_from_systems, scenario_record

__all__ = ["ScenarioBatch", "batch_from_records", "batch_from_systems", "scenario_record"]
