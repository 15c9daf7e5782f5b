# DQN experts of sb3-eil, in rl-zoo format (`python -m rl_zoo3.train -conf zoo_configs/dqn_experts.yml`).
# `sb3-eil train-expert --env ENV_ID` trains one through rl_zoo3's own training entry and writes
# the zip and its metadata (evaluation, gate threshold, versions, the command); see docs/experts.md.

# The paper's CarRacing expert (section 5.3, footnote 3): a DQN of dims 64, (8), 3 with tanh at
# the hidden layer, on the 64-value grass mask with three steering actions.
sb3_eil/CarRacingSteer-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[8], activation_fn=nn.Tanh)"
  learning_rate: !!float 1e-3
  buffer_size: 50000
  learning_starts: 5000
  batch_size: 64
  gamma: 0.99
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 1000
  exploration_fraction: 0.3
  exploration_final_eps: 0.05

# highway-fast-v0 with Kinematics features (our preset): highway-env's documented DQN settings.
sb3_eil/HighwayKinematics-v0:
  n_timesteps: !!float 2e4
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[256, 256])"
  learning_rate: !!float 5e-4
  buffer_size: 15000
  learning_starts: 200
  batch_size: 32
  gamma: 0.8
  train_freq: 1
  gradient_steps: 1
  target_update_interval: 50
  exploration_fraction: 0.7
