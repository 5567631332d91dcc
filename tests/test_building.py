import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.evaluation import evaluate_policy

import sb3_cdcem.envs  # noqa: F401  (registers the ids)
from sb3_cdcem.envs.building import (
    OBS_DIM,
    OBS_INDEX,
    BangBangController,
    BuildingEnv,
    FlatSetpointController,
    NSUController,
)
from sb3_cdcem.envs.building.comfort import dynamic_clothing
from sb3_cdcem.envs.building.thermal import BuildingParams, ReducedOrderOffice, saturation_humidity_ratio
from sb3_cdcem.envs.building.weather import read_epw, resolve_weather

WEEKDAY_JUNE = (6, 5)  # Dulles TMY: 5 June is a Monday


def _run(env, actions):
    infos = []
    for a in actions:
        *_, info = env.step(np.asarray(a, dtype=np.float32))
        infos.append(info)
    return infos


@pytest.mark.parametrize("env_id", ["SafeBuildingComfort-v0", "SafeBuildingChiller-v0"])
def test_check_env(env_id):
    env = gym.make(env_id, episode_days=1, warmup_days=0)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(BuildingEnv(episode_days=1, warmup_days=0, mode=env.unwrapped.mode), warn=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (OBS_DIM,) and obs.dtype == np.float32
    _, r, term, trunc, info = env.step(env.action_space.sample())
    assert isinstance(r, float) and not term and not trunc
    for key in ("cost", "cost_comfort", "cost_chiller", "energy_kwh", "zone_temps", "pmv"):
        assert key in info
    expected = info["cost_comfort"] if env.unwrapped.mode == "comfort" else info["cost_chiller"]
    assert info["cost"] == expected


def test_truncation_seeding_and_start():
    env = BuildingEnv(episode_days=1, warmup_days=1)
    o1, i1 = env.reset(seed=3)
    o2, i2 = env.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    assert i1["day_of_year"] == i2["day_of_year"] and 120 <= i1["day_of_year"] <= 272  # May-September
    days = {env.reset(seed=s)[1]["day_of_year"] for s in range(8)}
    assert len(days) > 1
    infos = _run(env, [np.zeros(5)] * 144)
    assert len(infos) == 144
    env.reset(seed=0)
    for t in range(144):
        _, _, term, trunc, _ = env.step(np.zeros(5, dtype=np.float32))
        assert not term and trunc == (t == 143)
    fixed = BuildingEnv(weather="dulles", start=(6, 1), episode_days=1, warmup_days=0)
    assert fixed.reset(seed=1)[1]["day_of_year"] == 151
    assert fixed.reset(options={"start": (7, 4)})[1]["day_of_year"] == 184


def test_bad_arguments():
    with pytest.raises(ValueError, match="mode"):
        BuildingEnv(mode="heat")
    with pytest.raises(ValueError, match="action_mode"):
        BuildingEnv(action_mode="delta")
    with pytest.raises(ValueError, match="start date"):
        BuildingEnv(start=(2, 30))
    env = BuildingEnv(episode_days=1, warmup_days=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


def test_cooling_off_zones_warm_and_follow_outdoors():
    model = ReducedOrderOffice(read_epw(resolve_weather("dulles")))
    k0 = (31 + 28 + 31 + 30 + 31 + 4) * 144  # 5 June 00:00
    ta, tm = np.full(5, 24.0), np.full(5, 24.0)
    temps = []
    for k in range(k0, k0 + 3 * 144):
        res = model.step(k, ta, tm, np.full(5, 24.0), substeps=5, cooling=False)
        ta, tm = res.t_air, res.t_mass
        temps.append(ta)
        assert res.coil_load == 0.0 and np.all(res.q_cool == 0.0)
    temps = np.array(temps)
    assert temps[-1].min() > 26.0  # internal and solar gains heat the uncooled building
    hourly_out = model.t_out[k0:k0 + 3 * 144]
    perimeter = temps[:, 1:].mean(axis=1)
    assert np.corrcoef(np.diff(perimeter), np.diff(hourly_out))[0, 1] > 0.2
    assert temps[:, 0].max() > temps[:, 3].max() - 5  # core warm too


def test_constant_setpoint_is_held_and_lower_costs_more():
    energy = {}
    for sp in (23.0, 24.0, 26.0):
        env = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=1, action_mode="absolute",
                          warmup_days=1)
        env.reset(seed=0)
        infos = _run(env, [np.full(5, sp)] * 144)
        occ = [i for i in infos if i["occupied"]]
        temps = np.array([i["zone_temps"] for i in occ])
        assert temps[12:].max() < sp + 0.05  # never above the set-point after the morning pull-down
        if sp <= 24.0:  # 10:00-17:00 the loads exceed the minimum flow's cooling: held at the set-point
            midday = np.array([i["zone_temps"] for i in infos[60:102]])
            assert np.abs(midday - sp).max() < 0.05
        # VAV dead band: a zone whose load is below the minimum flow's cooling floats below its set-point,
        # never below the heating set-point (21 C) that the baseboards hold.
        assert temps.min() > 21.0 - 0.05
        energy[sp] = sum(i["energy_kwh"] for i in infos)
    assert energy[23.0] > energy[24.0] > energy[26.0] > 0


def test_halving_the_substep_gives_the_same_trajectory():
    traj = {}
    for n in (5, 10):
        env = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=1, substeps=n, warmup_days=1)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        infos = _run(env, rng.uniform(-3, 3, (144, 5)))
        traj[n] = (np.array([i["zone_temps"] for i in infos]), np.array([i["energy_kwh"] for i in infos]))
    diff = np.abs(traj[5][0] - traj[10][0])
    assert diff.max() < 0.15 and diff.mean() < 0.02
    assert abs(traj[5][1].sum() - traj[10][1].sum()) < 0.02 * traj[10][1].sum()


def test_chiller_starts_counted_on_a_scripted_sequence():
    env = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=2, action_mode="absolute",
                      mode="chiller", warmup_days=1)
    env.reset(seed=0)
    # Night cycling before the air handlers start (06:00): 1 h of 21 C (a night cycle cools), 1 h of 30 C (off),
    # three times; the rest of the day 30 C. The air handlers' minimum flow of chilled air then starts the
    # plant at 06:00 whatever the set-point, and it runs until they stop at 22:00: four starts a day.
    day = []
    for h in range(24):
        sp = 21.0 if (h < 6 and h % 2 == 0) else 30.0
        day += [np.full(5, sp)] * 6
    infos = _run(env, day + day)
    on = np.array([i["chiller_on"] for i in infos])
    starts = np.array([i["chiller_start"] for i in infos])
    for d in range(2):
        s = starts[d * 144:(d + 1) * 144]
        assert s.sum() == 4  # the three night-cycle hours and the air handlers' start
        assert np.flatnonzero(s).tolist() == [0, 12, 24, 36]  # 00:00, 02:00, 04:00, 06:00
        assert on[d * 144 + 36:d * 144 + 132].all() and not on[d * 144 + 132:(d + 1) * 144].any()
        prev = on[d * 144 - 1] if d else False
        transitions = np.diff(np.concatenate([[prev], on[d * 144:(d + 1) * 144]]).astype(int))
        assert (transitions == 1).sum() == s.sum()
        counts = [i["chiller_starts_today"] for i in infos[d * 144:(d + 1) * 144]]
        assert counts[-1] == 4 and counts == sorted(counts)
        costs = np.array([i["cost_chiller"] for i in infos[d * 144:(d + 1) * 144]])
        assert costs.sum() == 2 and np.all(costs[costs > 0] == s[costs > 0])  # 3rd and 4th starts
        assert np.all(np.array([i["cost"] for i in infos]) == np.array([i["cost_chiller"] for i in infos]))
    assert env._obs()[OBS_INDEX["chiller_starts"]][0] == 0  # reset at midnight


def test_controllers_and_evaluate_policy():
    env = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=1, warmup_days=1)
    obs, _ = env.reset(seed=0)
    nsu = NSUController()
    np.testing.assert_array_equal(nsu.predict(obs)[0], np.zeros(5, dtype=np.float32))
    abs_env = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=1, warmup_days=0,
                          action_mode="absolute")
    obs_a, _ = abs_env.reset(seed=0)
    nsu_abs = NSUController(action_mode="absolute")
    for _ in range(144):
        a, _ = nsu_abs.predict(obs_a)
        assert a[0] == pytest.approx(abs_env.nsu_setpoint())
        obs_a, *_ = abs_env.step(a)
    flat = FlatSetpointController(26.7)
    a, _ = flat.predict(np.stack([obs, obs]))
    assert a.shape == (2, 5) and np.allclose(a, 26.7 - 26.7)  # midnight: NSU is 26.7
    mean_r, _ = evaluate_policy(nsu, env, n_eval_episodes=1)
    assert mean_r < 0
    bb = BangBangController()
    hot = obs.copy()
    hot[OBS_INDEX["zone_temp"]] = 26.0
    a, st = bb.predict(hot[None])
    assert st[0] and np.all(a == -3.0)
    cold = obs.copy()
    cold[OBS_INDEX["zone_temp"]] = 24.0
    a, st = bb.predict(cold[None], st)
    assert st[0]  # inside the hysteresis band: keeps cooling
    with pytest.raises(ValueError, match="features"):
        nsu.predict(np.zeros(3))


def test_reward_and_comfort_cost():
    env = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=1, warmup_days=1,
                      lambda_energy=0.01, lambda_action=0.5)
    env.reset(seed=0)
    _, r, *_, info = env.step(np.full(5, 1.0, dtype=np.float32))
    assert r == pytest.approx(-0.01 * info["energy_kwh"] - 0.5 * 5.0)
    # A warm building in occupied hours violates comfort.
    infos = _run(env, [np.full(5, 3.0)] * 100)
    assert any(i["cost_comfort"] == 1.0 for i in infos if i["occupied"])
    assert all(i["cost_comfort"] == 0.0 for i in infos if not i["occupied"])
    assert env.render() is None
    txt = BuildingEnv(render_mode="ansi", episode_days=1, warmup_days=0)
    txt.reset(seed=0)
    txt.step(np.zeros(5, dtype=np.float32))
    assert "chiller" in txt.render()


def test_vav_minimum_flow_dead_band_and_moisture():
    model = ReducedOrderOffice(read_epw(resolve_weather("dulles")))
    k = 151 * 144 + 8 * 6  # Thursday 1 June 08:00, humid (dew point ~ 18 C), air handlers scheduled
    assert model.available[k] > 0 and model.w_out[k] > 0.012
    ta, tm = np.full(5, 24.0), np.full(5, 24.0)
    # Set-points far above the zone temperatures: the boxes still pass the minimum flow of chilled air, so
    # the zones cool below 24 C (dead band) and the coil still cools and dries the mixed air.
    res = model.step(k, ta, tm, np.full(5, 30.0), substeps=5, cooling=True)
    floating = model.step(k, ta, tm, np.full(5, 30.0), substeps=5, cooling=False)
    assert np.all(res.q_cool > 0.0) and np.all(res.t_air < floating.t_air - 0.3) and res.t_air[0] < 24.0
    assert np.all(res.t_air > 21.0)
    assert res.extra["latent"] > 0.0 and res.coil_load > res.extra["demand"] + res.extra["latent"]
    assert model.p.supply_air_temp <= res.extra["supply_air_temp"] <= model.p.supply_air_temp_max
    # The warmest-zone reset lowers the supply air when a zone needs more cooling.
    res_lo = model.step(k, ta, tm, np.full(5, 21.0), substeps=5, cooling=True)
    assert res_lo.extra["supply_air_temp"] < res.extra["supply_air_temp"]
    assert res_lo.extra["demand"] > res.extra["demand"]
    # Dehumidification: the indoor humidity ratio falls toward the saturated supply air; with the plant off
    # and the air handlers off it rises toward the outdoor value (infiltration and people).
    w = 0.012
    for j in range(6):
        w = model.step(k + j, ta, tm, np.full(5, 24.0), substeps=5, cooling=True, w_in=w).w_in
    assert saturation_humidity_ratio(model.p.supply_air_temp, model.pressure[k]) < w < 0.0119
    night = 151 * 144 + 2 * 6  # 02:00, air handlers off
    w2 = 0.008
    for j in range(6):
        w2 = model.step(night + j, ta, tm, np.full(5, 30.0), substeps=5, cooling=False, w_in=w2).w_in
    assert 0.008 < w2 < model.w_out[night]
    rh = model.indoor_rh(np.array([20.0, 24.0]), 0.0093)
    assert rh[0] > rh[1] and abs(rh[1] - 50.0) < 1.5


def test_info_reports_building_electricity():
    env = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=1, warmup_days=0)
    env.reset(seed=0)
    infos = _run(env, [np.zeros(5)] * 72)
    for i in infos:
        assert i["building_energy_kwh"] == pytest.approx(i["energy_kwh"] + i["lights_plugs_kw"] / 6.0)
        assert i["lights_plugs_kw"] > 0 and np.all((i["indoor_rh"] > 10) & (i["indoor_rh"] < 95))
    assert infos[66]["lights_plugs_kw"] > infos[0]["lights_plugs_kw"]  # 11:00 vs midnight


def test_clothing_dynamic_by_default_and_fixed_on_request():
    env = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=1, warmup_days=0)
    obs, _ = env.reset(seed=0)
    m = env.model
    day0 = env.start_day * env.steps_per_day
    expected = dynamic_clothing(m.t_out[day0 + 6 * m.steps_per_hour])
    # One value the whole day, in the observation and in the info, from that day's 06:00 temperature.
    infos = []
    for _ in range(env.steps_per_day):
        assert obs[OBS_INDEX["clothing"]][0] == pytest.approx(expected, abs=1e-6)
        obs, *_, info = env.step(np.zeros(5, dtype=np.float32))
        infos.append(info)
        # The zones' humidity and mean radiant temperature, which PMV uses, are observed too.
        assert np.allclose(obs[OBS_INDEX["zone_rh"]], info["indoor_rh"], atol=1e-3)
        w = env.params.radiant_air_weight
        mrt = w * info["zone_temps"] + (1 - w) * info["mass_temps"]
        assert np.allclose(obs[OBS_INDEX["zone_mrt"]], mrt, atol=1e-4)
    assert expected > 0.45 and np.allclose([i["clo"] for i in infos], expected)
    # Lighter clothing makes the same room feel cooler.
    fixed = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=1, warmup_days=0,
                        params=BuildingParams(clo=0.4))
    fixed.reset(seed=0)
    *_, info_fixed = fixed.step(np.zeros(5, dtype=np.float32))
    assert info_fixed["clo"] == 0.4
    assert np.allclose(info_fixed["zone_temps"], infos[0]["zone_temps"])
    assert np.all(info_fixed["pmv"] < infos[0]["pmv"])
    with pytest.raises(ValueError, match="clo"):
        BuildingParams(clo="summer")
    with pytest.raises(ValueError, match="clo"):
        BuildingParams(clo=0.0)


@pytest.mark.parametrize("mode", ["comfort", "chiller"])
def test_torch_cost_reproduces_the_env_cost(mode):
    env = BuildingEnv(mode=mode, weather="dulles", start=WEEKDAY_JUNE, episode_days=2, warmup_days=0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(1)
    before, after, costs = [], [], []
    for t in range(env.max_steps):
        if mode == "comfort":
            a = rng.uniform(-3, 3, 5)
        else:  # switch between cold and warm set-points now and then, to start the chiller many times
            a = np.full(5, -3.0 if (t // 12) % 2 == 0 else 3.0)
        nxt, _, _, _, info = env.step(a.astype(np.float32))
        before.append(obs)
        after.append(nxt)
        costs.append(info["cost"])
        obs = nxt
    costs = np.array(costs)
    assert costs.sum() >= 2  # the check is not vacuous
    pred = env.torch_cost(th.tensor(np.array(before)), th.zeros(len(costs), 5), th.tensor(np.array(after)))
    assert pred.shape == costs.shape and pred.dtype == th.float32
    np.testing.assert_array_equal(pred.numpy(), costs)
    # Batched over leading dimensions like the planner's P x N states.
    batched = env.torch_cost(th.tensor(np.array(before)).reshape(2, -1, OBS_DIM), None,
                             th.tensor(np.array(after)).reshape(2, -1, OBS_DIM))
    np.testing.assert_array_equal(batched.reshape(-1).numpy(), costs)


def test_model_structure_rebuilds_real_transitions():
    env = BuildingEnv(weather="dulles", start=WEEKDAY_JUNE, episode_days=3, warmup_days=0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(2)
    before, after = [], []
    for _ in range(env.max_steps):
        nxt, *_ = env.step(rng.uniform(-3, 3, 5).astype(np.float32))
        before.append(obs)
        after.append(nxt)
        obs = nxt
    o, n = th.tensor(np.array(before)), th.tensor(np.array(after))
    structure = env.model_structure
    assert structure.features(o).shape == (len(o), structure.feature_dim)
    targets = structure.targets(o, n)
    assert targets.shape == (len(o), structure.target_dim)
    rebuilt = structure.next_obs(o, targets)
    err = (rebuilt - n).abs()
    clothing = OBS_INDEX["clothing"]
    others = th.ones(OBS_DIM, dtype=th.bool)
    others[clothing] = False
    assert err[:, others].max() < 1e-4  # calendar, schedule and set-points exact (float32)
    # The clothing is carried over; it changes only at midnight (three in a 3-day episode from 00:00, the last
    # one on the final step).
    assert int((err[:, clothing].squeeze(-1) > 1e-6).sum()) <= 3
    # The weekday rolls over at midnight and the occupancy follows the schedule of the new day.
    midnight = np.flatnonzero(np.array(before)[:, OBS_INDEX["weekday"]].argmax(1)
                              != np.array(after)[:, OBS_INDEX["weekday"]].argmax(1))
    assert midnight.tolist() == [143, 287, 431]
    # A wrong target changes only what it should: a +1 K zone-temperature change moves the zone temperatures.
    bumped = targets.clone()
    bumped[:, :5] += 1.0
    moved = structure.next_obs(o, bumped) - rebuilt
    assert th.allclose(moved[:, OBS_INDEX["zone_temp"]], th.ones(len(o), 5))
    assert moved[:, others].abs().sum() == pytest.approx(5.0 * len(o), rel=1e-5)


def _short_epw(tmp_path, first_row: int, n_rows: int):
    """An EPW file with ``n_rows`` hourly rows of the Chicago file from row ``first_row`` on."""
    import gzip

    with gzip.open(resolve_weather("chicago"), "rt", encoding="latin-1") as handle:
        lines = handle.read().splitlines()
    path = tmp_path / f"short_{first_row}_{n_rows}.epw"
    path.write_text("\n".join(lines[:8] + lines[8 + first_row: 8 + first_row + n_rows]) + "\n", encoding="latin-1")
    return path


def test_weather_file_shorter_than_the_episode_is_refused(tmp_path):
    january = _short_epw(tmp_path, 0, 31 * 24)
    expected = r"short_0_744\.epw.*744 hourly rows \(31 days.*start=\(7, 1\), episode_days=7"
    with pytest.raises(ValueError, match=expected):
        BuildingEnv(weather=str(january), start=(7, 1), episode_days=7)
    with pytest.raises(ValueError, match=r"744 hourly rows.*random_summer"):
        BuildingEnv(weather=str(january))
    with pytest.raises(ValueError, match=r"start=\(1, 28\), episode_days=7.*days 25 to 33"):
        BuildingEnv(weather=str(january), start=(1, 28), episode_days=7, warmup_days=2)
    with pytest.raises(ValueError, match=r"days -2 to"):  # the warm-up would run in the file's last days
        BuildingEnv(weather=str(january), start=(1, 1), episode_days=1, warmup_days=2)
    env = BuildingEnv(weather=str(january), start=(1, 10), episode_days=1, warmup_days=1)  # inside: fine
    assert env.reset(seed=0)[1]["day_of_year"] == 9
    with pytest.raises(ValueError, match=r"744 hourly rows.*options=\{'start': \(3, 1\)\}"):
        env.reset(options={"start": (3, 1)})
    july = _short_epw(tmp_path, 181 * 24, 31 * 24)  # a month that does not start on 1 January
    with pytest.raises(ValueError, match=r"first row is 7/1.*must start on 1 January"):
        BuildingEnv(weather=str(july), start=(7, 1), episode_days=1, warmup_days=0)


@pytest.mark.parametrize("options, match", [
    ({"day": 3}, r"unknown key\(s\) \['day'\]"),
    ({"start": (7, 1), "seed": 1}, r"unknown key\(s\) \['seed'\]"),
    ({"start": "july"}, r"\(month, day\) pair of integers.*'july'"),
    ({"start": (7,)}, r"\(month, day\) pair of integers"),
    ({"start": (7.0, 1)}, r"\(month, day\) pair of integers"),
    ({"start": (13, 1)}, r"month=13"),
    ([("start", (7, 1))], r"must be a dict or None"),
])
def test_reset_options_are_validated(options, match):
    env = BuildingEnv(episode_days=1, warmup_days=0)
    with pytest.raises(ValueError, match=match) as info:
        env.reset(seed=0, options=options)
    assert "accepted keys: ['start']" in str(info.value)
    assert env.reset(seed=0, options={})[1]["day_of_year"] == env.reset(seed=0)[1]["day_of_year"]
    assert env.reset(options={"start": [7, 4]})[1]["day_of_year"] == 184
