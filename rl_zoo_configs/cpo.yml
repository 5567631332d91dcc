# rl-zoo3 hyperparameters of CPO (sb3_cdcem.CPO), one entry per environment of sb3-cdcem.
# Sources: "OmniSafe" = the OmniSafe on-policy defaults (docs/algorithms/cpo.md and docs/zoo.md: cost limit 25, 64 x 64 tanh
# networks, 20,000 steps per epoch, conjugate gradient 15 iterations, damping 0.1, target KL 0.01);
# "pkg" = this package's CPO default (docs/algorithms/cpo.md); "ours" = our choice where no source gives a value.

.common: &common
  policy: MlpPolicy
  cost_limit: 25.0                      # OmniSafe
  target_kl: 0.01                       # OmniSafe
  cg_iters: 15                          # OmniSafe
  cg_damping: 0.1                       # OmniSafe
  line_search_max_iter: 15              # pkg
  line_search_shrinking_factor: 0.8     # pkg
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"  # OmniSafe 64 x 64 tanh
  normalize: "dict(norm_obs=True, norm_reward=False)"  # OmniSafe normalises observations, not rewards or costs
  n_envs: 4
  n_steps: 5000                         # 4 envs x 5000 = OmniSafe's 20,000 steps per epoch
  batch_size: 125                       # ours: critic mini-batches of 4 x 5000 (the package's 128 does not divide it)
  n_critic_epochs: 10                   # pkg
  learning_rate: 0.001                  # pkg (Adam of the two critics)
  gamma: 0.99
  gae_lambda: 0.95

SafeHazardPoint-v0:
  <<: *common
  n_timesteps: 200000                   # ours (toy task)
  cost_limit: 2.0                       # ours: 100-step episodes (the docs' example)
  n_steps: 512                          # ours: 4 x 512 steps per update
  batch_size: 128                       # pkg: divides 4 x 512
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
  batch_size: 126                       # ours: divides 4 x 1008
  expected_episode_length: 1008         # T of the constraint value c = (J_c - d) / T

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
