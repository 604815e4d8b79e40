# PPO fine-tuning of the switching-graph network (pin_env/policies/sb3.py) from its supervised
# pretraining; run by python -m training.finetune (which sets policy_kwargs.pretrained).
# A one-step episode (gamma 0): the reward is the regret b* − b; small steps keep the pretrained ranking.
pin_env/Pinning-v0:
  n_envs: 8
  policy: 'GraphActorCriticPolicy'
  n_steps: 32
  batch_size: 256
  n_epochs: 2
  learning_rate: !!float 5e-5
  clip_range: 0.1
  gamma: 0.0
  gae_lambda: 1.0
  ent_coef: 0.0
  env_kwargs:
    action_format: discrete
    observation_format: dict
    reward: regret
    pool_size: 8192
    scenario:
      family: erdos_renyi
      num_nodes: 10
      num_topologies: 4
      edge_prob: 0.3
      directed: true
      period: {uniform: [0.5, 8.0]}
      gains: [1.0, 5.0, 10.0]

# k = 2 pins, one per step (gamma 1), gain w = 10.
pin_env/PinningBudget-v0:
  n_envs: 8
  policy: 'GraphActorCriticPolicy'
  n_steps: 32
  batch_size: 256
  n_epochs: 2
  learning_rate: !!float 1e-4
  clip_range: 0.1
  gamma: 1.0
  gae_lambda: 1.0
  ent_coef: 0.0
  env_kwargs:
    k: 2
    gain: 10.0
    observation_format: dict
    reward: regret
    pool_size: 2048
    scenario:
      family: erdos_renyi
      num_nodes: 10
      num_topologies: 4
      edge_prob: 0.3
      directed: true
      period: {uniform: [0.5, 8.0]}
      gains: [1.0, 5.0, 10.0]
