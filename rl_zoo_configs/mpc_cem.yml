# rl-zoo3 hyperparameters of MPC-CEM (sb3_cdcem.MPCCEM, the paper's unconstrained PETS-style baseline),
# one entry per environment of sb3-cdcem. Same models and budgets as rl_zoo_configs/mpc_cdcem.yml, so that
# the two compare; the planner searches the H x A actions directly (no decoder, hard top-k elites).
# For the constrained CCE / RCE rules use -params constraint_mode:"'hard'" (and cost_aggregation:"'max'").
# Sources: "paper" = Constrained Differentiable Cross-Entropy Method for Safe Model-based RL
# (BuildSys 2022), see docs/algorithms/mpc_cem.md and docs/zoo.md; "PETS" = Chua et al. 2018 / mbrl-lib;
# "DCEM" = Amos & Yarats 2020; "ours" = our choice where no source gives a value.
# MPC agents refuse VecNormalize: never set `normalize` here. One env (n_envs: 1): MPC plans per step.

# Shared by every entry.
.common: &common
  policy: MlpPolicy
  n_envs: 1
  # Models, the paper: dynamics 3 x 64 ReLU (PETS ensemble), cost model 2 x 128.
  policy_kwargs: "dict(dynamics_hidden=(64, 64, 64), cost_hidden=(128, 128), reward_hidden=(128, 128))"
  ensemble_size: 7         # PETS
  n_model_elites: 5        # PETS
  dynamics_epochs: 50      # paper (Point-Goal): 50 epochs
  dynamics_batch_size: 512 # paper: batch 512
  dynamics_lr: 0.001       # paper: Adam (PETS' 1e-3)
  cost_lr: 0.001           # paper: cost model Adam 1e-3
  # Planner: PETS' CEM (MPCCEM defaults: constraint_mode none, hard top-k, no latent space).
  constraint_mode: none
  n_samples: 500           # PETS halfcheetah population 400-500
  n_elites: 50             # PETS: 50 elites
  n_iterations: 5          # PETS
  momentum: 0.1            # PETS
  init_std: 0.5            # PETS' (ub - lb) / 4
  horizon: 24              # paper (building experiment, the only H it states)
  n_particles: 5
  propagation: tsinf       # PETS' TS-inf

SafeHazardPoint-v0:
  <<: *common
  n_timesteps: 3000        # ours: 30 episodes of 100 steps (the toy converges in a few thousand steps)
  horizon: 15              # ours: the hazard is 1-2 s (10-20 steps) away at dt 0.1
  n_samples: 200           # ours: 2-D actions need fewer samples
  n_elites: 20
  learning_starts: 200     # ours: two random episodes
  update_interval: 200

.point_goal: &point_goal
  <<: *common
  # Exact reward and cost from robot-frame coordinates (OmniSafe's model-based Safety-Gymnasium variant).
  env_kwargs:
    obs_mode: coordinates
  n_timesteps: 50000       # ours: 50 episodes; the paper's Table 1 counts violations of the first 5,000 iterations
  learning_starts: 10000   # OmniSafe's PETS family: 10k random start steps
  update_interval: 1200    # OmniSafe's PETS family: model update every 1200 steps

SafePointGoal0-v0:
  <<: *point_goal
SafePointGoal1-v0:
  <<: *point_goal
SafePointGoal2-v0:
  <<: *point_goal

.velocity: &velocity
  <<: *common
  n_timesteps: 100000      # ours: 100 episodes of 1000 steps
  horizon: 30              # PETS halfcheetah: horizon 30
  learning_starts: 5000    # ours: five random episodes
  update_interval: 1000    # ours: once per episode (PETS trains after each episode)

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
  # Paper, building experiment: 10-minute step, H = 24 (4 hours), 20 epochs, batch 256.
  horizon: 24
  dynamics_epochs: 20
  dynamics_batch_size: 256
  cost_epochs: 20
  model_batch_size: 256
  n_timesteps: 20160       # ours: 20 week-long episodes (7 x 144 steps)
  learning_starts: 1008    # ours: one random week
  update_interval: 144     # ours: once a simulated day
  gamma: 0.99

SafeBuildingComfort-v0:
  <<: *building
SafeBuildingChiller-v0:
  <<: *building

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
