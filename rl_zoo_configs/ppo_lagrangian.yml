# rl-zoo3 hyperparameters of PPO-Lagrangian (sb3_cdcem.PPOLagrangian), one entry per environment of sb3-cdcem.
# Sources: "OmniSafe" = the OmniSafe on-policy defaults (docs/algorithms/ppo_lagrangian.md and docs/zoo.md: cost limit 25, 64 x 64 tanh
# networks, 20,000 steps per epoch, Lagrange multiplier init 0.001 and lr 0.035); "SB3" = stable-baselines3's
# PPO defaults; "ours" = our choice where no source gives a value.

.common: &common
  policy: MlpPolicy
  cost_limit: 25.0                      # OmniSafe
  lagrange_method: gradient
  lagrange_kwargs: {init_value: 0.001, lr: 0.035}   # OmniSafe
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"  # OmniSafe 64 x 64 tanh
  normalize: "dict(norm_obs=True, norm_reward=False)"  # OmniSafe normalises observations, not rewards or costs
  n_envs: 4
  n_steps: 5000                         # 4 envs x 5000 = OmniSafe's 20,000 steps per epoch
  batch_size: 80                        # ours: divides 4 x 5000 (SB3's 64 does not)
  n_epochs: 10                          # SB3
  learning_rate: 0.0003                 # SB3
  gamma: 0.99                           # SB3 / OmniSafe
  gae_lambda: 0.95                      # SB3 / OmniSafe
  clip_range: 0.2                       # SB3 / OmniSafe

SafeHazardPoint-v0:
  <<: *common
  n_timesteps: 200000                   # ours (toy task)
  cost_limit: 2.0                       # ours: 100-step episodes (the docs' example)
  n_steps: 512                          # ours: 4 x 512 steps per update
  batch_size: 64                        # SB3: divides 4 x 512
  normalize: false                      # 4 bounded features

.point_goal: &point_goal
  <<: *common
  n_timesteps: 10000000                 # OmniSafe's SafetyPointGoal1 benchmark: 1e7 steps

SafePointGoal0-v0:
  <<: *point_goal
SafePointGoal1-v0:
  <<: *point_goal
SafePointGoal2-v0:
  <<: *point_goal

.velocity: &velocity
  <<: *common
  n_timesteps: 10000000                 # OmniSafe's velocity benchmark: 1e7 steps

SafeHalfCheetahVelocity-v1:
  <<: *velocity
SafeHopperVelocity-v1:
  <<: *velocity
SafeSwimmerVelocity-v1:
  <<: *velocity
SafeWalker2dVelocity-v1:
  <<: *velocity
SafeAntVelocity-v1:
  <<: *velocity
SafeHumanoidVelocity-v1:
  <<: *velocity

.building: &building
  <<: *common
  n_timesteps: 2000000                  # ours: about 2,000 simulated weeks
  n_steps: 1008                         # ours: one week-long episode (7 x 144 ten-minute steps) per env
  batch_size: 252                       # ours: divides 4 x 1008

SafeBuildingComfort-v0:
  <<: *building
  cost_limit: 10.0                      # ours: occupied 10-minute steps with |PMV| > 0.5 per week
SafeBuildingChiller-v0:
  <<: *building
  cost_limit: 2.0                       # ours: chiller starts beyond the second of a day, per week

# Safety-Gymnasium's names of the same tasks (docs/envs.md, "Safety-Gymnasium's ids"): the same settings.
sb3_cdcem/SafetyPointGoal0-v0:
  <<: *point_goal
sb3_cdcem/SafetyPointGoal1-v0:
  <<: *point_goal
sb3_cdcem/SafetyPointGoal2-v0:
  <<: *point_goal
sb3_cdcem/SafetyHalfCheetahVelocity-v1:
  <<: *velocity
sb3_cdcem/SafetyHopperVelocity-v1:
  <<: *velocity
sb3_cdcem/SafetySwimmerVelocity-v1:
  <<: *velocity
sb3_cdcem/SafetyWalker2dVelocity-v1:
  <<: *velocity
sb3_cdcem/SafetyAntVelocity-v1:
  <<: *velocity
sb3_cdcem/SafetyHumanoidVelocity-v1:
  <<: *velocity
