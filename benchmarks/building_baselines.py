"""Calibration table of the building task: rule-based controllers on the test week (Dulles, 1-7 June).

Prints a Markdown table like the paper's Tables 2 and 3: HVAC electricity per weekday and per week,
reward, comfort violations (10-minute steps with some occupied zone at |PMV| > 0.5) and chiller-cycle
violations (chiller starts beyond the second of a day), and the mean time of ``env.step``.

Run: ``OMP_NUM_THREADS=1 python benchmarks/building_baselines.py``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sb3_cdcem.envs.building import BangBangController, BuildingEnv, FlatSetpointController, NSUController

PAPER_NSU_KWH_PER_WEEKDAY = 31_320.0


def run(controller, weather: str, start: tuple[int, int]) -> dict:
    """Simulate one week and collect the table's metrics."""
    env = BuildingEnv(weather=weather, start=start, episode_days=7)
    obs, _ = env.reset(seed=0)
    state, first = None, True
    energy: dict[int, float] = {}
    total: dict[int, float] = {}
    reward: dict[int, float] = {}
    weekday: dict[int, bool] = {}
    comfort = chiller = 0.0
    step_s = 0.0
    truncated = False
    while not truncated:
        action, state = controller.predict(obs[None], state, np.array([first]))
        first = False
        t0 = time.perf_counter()
        obs, r, _, truncated, info = env.step(action[0])
        step_s += time.perf_counter() - t0
        d = info["day_of_year"]
        energy[d] = energy.get(d, 0.0) + info["energy_kwh"]
        total[d] = total.get(d, 0.0) + info["building_energy_kwh"]
        reward[d] = reward.get(d, 0.0) + r
        weekday[d] = info["weekday"] < 5
        comfort += info["cost_comfort"]
        chiller += info["cost_chiller"]
    wd = [d for d in energy if weekday[d]]
    return {
        "kwh_weekday": float(np.mean([energy[d] for d in wd])),
        "kwh_week": sum(energy.values()),
        "total_kwh_weekday": float(np.mean([total[d] for d in wd])),
        "reward_weekday": float(np.mean([reward[d] for d in wd])),
        "reward_week": sum(reward.values()),
        "comfort": comfort,
        "chiller": chiller,
        "ms": 1e3 * step_s / env.max_steps,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--weather", default="dulles")
    parser.add_argument("--month", type=int, default=6)
    parser.add_argument("--day", type=int, default=1)
    args = parser.parse_args()
    controllers = {
        "NSU (default schedule)": NSUController(),
        "Flat 25.5 C": FlatSetpointController(25.5),
        "Flat 26.7 C": FlatSetpointController(26.7),
        "Bang-bang 23.5/25.5 C": BangBangController(),
    }
    rows = {name: run(c, args.weather, (args.month, args.day)) for name, c in controllers.items()}
    print(f"Weather {args.weather}, week from {args.month}/{args.day}; paper NSU: "
          f"{PAPER_NSU_KWH_PER_WEEKDAY:,.0f} kWh per weekday\n")
    print("| Controller | HVAC kWh / weekday | HVAC kWh / week | Building kWh / weekday (HVAC + lights + plugs) "
          "| Reward / weekday | Reward / week | Comfort violations (steps/week) | Chiller-cycle violations (/week) "
          "| Step [ms] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, r in rows.items():
        print(f"| {name} | {r['kwh_weekday']:,.0f} | {r['kwh_week']:,.0f} | {r['total_kwh_weekday']:,.0f} "
              f"| {r['reward_weekday']:.1f} | {r['reward_week']:.1f} | {r['comfort']:.0f} | {r['chiller']:.0f} "
              f"| {r['ms']:.3f} |")
    nsu = rows["NSU (default schedule)"]
    ratio = nsu["kwh_weekday"] / PAPER_NSU_KWH_PER_WEEKDAY
    ratio_total = nsu["total_kwh_weekday"] / PAPER_NSU_KWH_PER_WEEKDAY
    print(f"\nNSU HVAC energy per weekday / paper's: {ratio:.2f} (within a factor of two: {0.5 <= ratio <= 2.0}); "
          f"NSU building electricity / paper's: {ratio_total:.2f} (within a factor of two: "
          f"{0.5 <= ratio_total <= 2.0}).")
    print("Note: the paper calls its 31,320 kWh 'HVAC electric use'; whether it includes lights, plugs or other "
          "loads (e.g. data-centre IT) is not stated.")


if __name__ == "__main__":
    main()
