# k = 2 controllers of the PettingZoo env pin_env/multi_pinning-v0, trained through SuperSuit with one
# shared node-scoring policy (pin_env/policies/scorer.py, controllers=2). Two rounds: both controllers pin,
# then each sees every pin and may move its own. Gain w = 10 for both, as the budget model.
# python -m training.train --algo ppo --env pin_env/multi_pinning-v0 --conf-file training/hyperparams/ppo_marl.yml
# (rl-zoo3 does not train PettingZoo envs; this file is read by training/train.py only.)
pin_env/multi_pinning-v0:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'NodeScoringPolicy'
  n_steps: 32
  batch_size: 512
  n_epochs: 4
  learning_rate: !!float 1e-3
  gamma: 1.0
  gae_lambda: 1.0
  ent_coef: 0.003
  env_kwargs:
    num_controllers: 2
    rounds: 2
    reward: regret
    pool_size: 2048
    scenario:
      family: erdos_renyi
      num_nodes: 10
      num_topologies: 4
      edge_prob: 0.3
      directed: true
      period: {uniform: [0.5, 8.0]}
      gains: [10.0]
  policy_kwargs: "dict(num_topologies=4, state_dim=2, num_gains=1, controllers=2, multi_round=True, hidden=32)"
