# Behavioural cloning: the expert always drives; rl-baselines3-zoo's format, one entry per env id.
#
#   sb3-eil train --algo bc --env sb3_eil/RightTurn-v0             # safe reader (docs/zoo.md)
#   python -m sb3_eil.zoo train --algo bc --env sb3_eil/RightTurn-v0   # rl_zoo3's own reader
#
# Keys: `n_timesteps` (env steps, expert takeovers included), `policy`, `policy_kwargs` (a
# mapping), the algorithm's hyperparameters (BC's constructor arguments), and
# `env_wrapper: sb3_eil.wrappers.intervention_wrapper` with the expert and its gate:
#   expert        default expert of the env id when omitted; a `package.module:attr` factory
#                 (called with `expert_kwargs`), or a DQN zip path (DQNExpert.load)
#   threshold     ThresholdGate: the expert takes over when its cost of the learner's action
#                 exceeds it (`release`: hand-back level); omitted: the expert's default_threshold
#   gate          another gate, `package.module:attr` built with `gate_kwargs`
#   expert_obs    `package.module:attr` giving the expert its own observation of the env
# The wrapper starts in monitor mode: BC switches its training env to expert mode; the zoo's
# eval env stays in monitor mode, where the gate counts the takeovers the learner would get.
# Numbers in YAML: write 0.001 or 1.0e-3 (PyYAML reads 1e-3 as a string).
# Repeated entries are YAML merge keys: `&name` names an entry, `<<: *name` copies its keys
# and the keys written after it override them (both readers resolve them).

# -- the motion-primitive driving tasks (section 5.1): a linear cost over the 5 primitive
# features, as for EIL; 24 iterations after one expert demonstration are about 25 episodes of
# 60-105 steps.
sb3_eil/Hallway-v0: &driving
  n_timesteps: 1500
  policy: ActionFeaturePolicy
  policy_kwargs: {net_arch: []}
  env_wrapper:
    - sb3_eil.wrappers.intervention_wrapper:
        expert: sb3_eil.envs.driving:default_expert
        threshold: 0.0
  callback:
    - sb3_eil.common.callbacks.TrajectoryFigureCallback
    - sb3_eil.common.callbacks.PolicyRolloutCallback:
        every: 4
  margin: 1.0
  learning_rate: 0.01
  batch_size: 256
  n_demo_episodes: 1

sb3_eil/RightTurn-v0:
  <<: *driving
  n_timesteps: 1600

sb3_eil/Track-v0:
  <<: *driving
  n_timesteps: 2600

# -- Appendix B's counter-example: tabular features; episodes are 2-3 steps.
sb3_eil/CounterExample-v0:
  n_timesteps: 60
  policy: ActionFeaturePolicy
  env_wrapper:
    - sb3_eil.wrappers.intervention_wrapper:
        expert: sb3_eil.envs.counter_example:counter_example_expert
        threshold: 9.0
  learning_rate: 0.01

# -- CarRacing (section 5.3): three steering actions on the 8x8 grass mask, the DQN expert of
# `sb3-eil train-expert`. Its gate is the expert's calibrated default_threshold (a quantile of
# its own -Q); set `threshold:` to override it. About 950 steps per episode.
sb3_eil/CarRacingSteer-v0:
  n_timesteps: 24000
  policy: MlpPolicy
  policy_kwargs: {net_arch: [8]}
  env_wrapper:
    - sb3_eil.wrappers.intervention_wrapper:
        expert: sb3_eil.experts:make_expert
        expert_kwargs: {env_id: sb3_eil/CarRacingSteer-v0}
  learning_rate: 0.01
  batch_size: 256

# -- highway-env: highway-fast-v0 with Kinematics observations and meta-actions (our preset adds
# action masks). The DQN expert of `sb3-eil train-expert`, gate at its default_threshold.
sb3_eil/HighwayKinematics-v0: &highway
  n_timesteps: 1000
  policy: MlpPolicy
  policy_kwargs: {net_arch: [64, 64]}
  env_wrapper:
    - sb3_eil.wrappers.intervention_wrapper:
        expert: sb3_eil.experts:make_expert
        expert_kwargs: {env_id: sb3_eil/HighwayKinematics-v0}
  learning_rate: 0.001
  batch_size: 256

# highway-fast-v0 as registered by highway-env (same observation and actions, no action masks).
highway-fast-v0:
  <<: *highway

# Pixels for the learner, Kinematics for its expert.
sb3_eil/HighwayPixels-v0:
  n_timesteps: 1000
  policy: CnnPolicy
  env_wrapper:
    - sb3_eil.wrappers.intervention_wrapper:
        expert: sb3_eil.experts:make_expert
        expert_kwargs: {env_id: sb3_eil/HighwayPixels-v0}
        expert_obs: sb3_eil.envs.highway:kinematics_observation
  learning_rate: 0.001
  batch_size: 64
  gradient_steps: 50  # the most minibatch steps of a refit: CNN steps on frames are slow
