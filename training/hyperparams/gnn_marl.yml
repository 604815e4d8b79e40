# gnn-marl-k2: the switching-graph network (initialised from gnn-budget-k2) as the shared policy of the
# 2 controllers of the PettingZoo env pin_env/multi_pinning-v0, through SuperSuit (one slot per controller).
# Round 1: controller j plays step j of the network's greedy chain; round 2: controller 0 best-responds to
# controller 1's pin, controller 1 keeps it (pin_env/policies/controllers.py). PPO fine-tunes the network.
# python -m training.train --algo ppo --env pin_env/multi_pinning-v0 --conf-file training/hyperparams/gnn_marl.yml
pin_env/multi_pinning-v0:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MultiControllerGraphPolicy'
  n_steps: 16
  batch_size: 256
  n_epochs: 2
  learning_rate: !!float 3e-5
  clip_range: 0.1
  gamma: 1.0
  gae_lambda: 1.0
  ent_coef: 0.0
  env_kwargs:
    num_controllers: 2
    rounds: 2
    reward: regret
    pool_size: 2048
    observation_format: dict
    scenario:
      family: erdos_renyi
      num_nodes: 10
      num_topologies: 4
      edge_prob: 0.3
      directed: true
      period: {uniform: [0.5, 8.0]}
      gains: [10.0]
  policy_kwargs: "dict(pretrained='training/models/gnn-budget-k2/model.pt', controllers=2, rounds=2, temperature=0.25)"
