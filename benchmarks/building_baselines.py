"""Calibration table of the building task: rule-based controllers on the test week (Dulles, 1-7 June).

Prints a Markdown table like the paper's Tables 2 and 3: HVAC electricity per weekday and per week,
reward, comfort violations (10-minute steps with some occupied zone at |PMV| > 0.5) and chiller-cycle
violations (chiller starts beyond the second of a day), and the mean time of ``env.step``.

Then, unless ``--no-annual``, a second table puts NSU's annual electricity by end use on Chicago weather
beside the DOE benchmark of the same building (Buildings Energy Data Book, table 3.6.9: the 498,588 ft2,
12-floor new large office in Chicago, site energy by end use): the check that the model's HVAC
electricity is of the right size, independent of the paper's figure. It prints PASS / FAIL for the model's two
calibration checks: cooling + fans within ``HVAC_RATIO_TOLERANCE`` (1.5x) of the benchmark's, either way, and
lights + plugs within ``LIGHTS_PLUGS_TOLERANCE`` (5 %).

Run: ``OMP_NUM_THREADS=1 python benchmarks/building_baselines.py``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sb3_cdcem.envs.building import BangBangController, BuildingEnv, FlatSetpointController, NSUController

PAPER_NSU_KWH_PER_WEEKDAY = 31_320.0
# Buildings Energy Data Book 3.6.9, Chicago (5A), thousand Btu per ft2 and year; benchmark floor area 498,588 ft2.
DOE_BENCHMARK_KBTU_PER_FT2 = {"cooling": 6.4, "ventilation (fans)": 1.7, "interior lighting": 10.7,
                              "interior equipment": 15.94}
DOE_BENCHMARK_FT2 = 498_588.0
KWH_PER_KBTU = 1.0 / 3.41214
HVAC_RATIO_TOLERANCE = 1.5  # cooling + fans: model / benchmark in [1 / 1.5, 1.5]
LIGHTS_PLUGS_TOLERANCE = 0.05  # lights + plugs: model / benchmark in [0.95, 1.05]


def calibration_checks(hvac_ratio: float, lights_plugs_ratio: float) -> list[tuple[str, bool]]:
    """The model's two calibration checks against the DOE benchmark, each with its verdict.

    :param hvac_ratio: annual cooling + fans electricity, model / benchmark
    :param lights_plugs_ratio: annual lights + plugs electricity, model / benchmark
    :return: ``(description with the numbers, passed)`` per check
    """
    hvac_ok = 1.0 / HVAC_RATIO_TOLERANCE <= hvac_ratio <= HVAC_RATIO_TOLERANCE
    lp_ok = abs(lights_plugs_ratio - 1.0) <= LIGHTS_PLUGS_TOLERANCE + 1e-12  # 1.05 itself passes
    return [(f"cooling + fans / DOE benchmark = {hvac_ratio:.2f} (within {HVAC_RATIO_TOLERANCE}x either way)", hvac_ok),
            (f"lights + plugs / DOE benchmark = {lights_plugs_ratio:.3f} (within {LIGHTS_PLUGS_TOLERANCE:.0%})", lp_ok)]


def annual_end_uses(weather: str = "chicago") -> dict[str, float]:
    """NSU over a whole year (1 January to 31 December): electricity by end use [MWh].

    :param weather: weather file name or path
    :return: MWh per end use: cooling (chillers, pumps, towers), fans, lights and plugs, electric heating
    """
    env = BuildingEnv(weather=weather, start=(1, 1), episode_days=365, warmup_days=0)
    obs, _ = env.reset(seed=0)
    controller = NSUController()
    kwh = {"cooling": 0.0, "ventilation (fans)": 0.0, "lights and plugs": 0.0, "electric heating": 0.0}
    hours = env.model.step_seconds / 3600.0
    for _ in range(env.max_steps):
        action, _ = controller.predict(obs)
        obs, _, _, _, info = env.step(action)
        pk = info["power_kw"]
        kwh["cooling"] += (pk["chillers"] + pk["pumps"] + pk["towers"]) * hours
        kwh["ventilation (fans)"] += pk["fans"] * hours
        kwh["lights and plugs"] += info["lights_plugs_kw"] * hours
        kwh["electric heating"] += pk["heating"] * hours
    return {k: v / 1e3 for k, v in kwh.items()}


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
    parser.add_argument("--no-annual", action="store_true", help="skip the annual DOE-benchmark table (~1 min)")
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
    print(f"\nNSU HVAC energy per weekday / paper's: {ratio:.2f}; NSU building electricity (HVAC + lights + plugs) / "
          f"paper's: {ratio_total:.2f}. Not a check: the paper's figure is not reachable by a model of this building "
          "(docs/building.md, 'Energy: what is compared'); energy is compared as percent saved against NSU.")
    if args.no_annual:
        return
    ours = annual_end_uses("chicago")
    doe = {k: v * DOE_BENCHMARK_FT2 * KWH_PER_KBTU / 1e3 for k, v in DOE_BENCHMARK_KBTU_PER_FT2.items()}
    doe_lp = doe["interior lighting"] + doe["interior equipment"]
    print("\nNSU, Chicago, whole year, against the DOE benchmark of the same building (Buildings Energy Data Book "
          "3.6.9), MWh per year:\n")
    print("| End use | This model | DOE benchmark | ratio |")
    print("|---|---:|---:|---:|")
    for name, d in (("cooling", doe["cooling"]), ("ventilation (fans)", doe["ventilation (fans)"])):
        print(f"| {name} | {ours[name]:,.0f} | {d:,.0f} | {ours[name] / d:.2f} |")
    hvac, doe_hvac = ours["cooling"] + ours["ventilation (fans)"], doe["cooling"] + doe["ventilation (fans)"]
    print(f"| cooling + fans | {hvac:,.0f} | {doe_hvac:,.0f} | {hvac / doe_hvac:.2f} |")
    lp = ours["lights and plugs"]
    print(f"| lights and plugs | {lp:,.0f} | {doe_lp:,.0f} | {lp / doe_lp:.2f} |")
    print(f"| electric heating (DOE: gas, not compared) | {ours['electric heating']:,.0f} | - | - |")
    print("\nCalibration checks (NSU, Chicago, whole year):")
    for text, ok in calibration_checks(hvac / doe_hvac, lp / doe_lp):
        print(f"- {text}: {'PASS' if ok else 'FAIL'}")
    summer = PAPER_NSU_KWH_PER_WEEKDAY * 5 * 22 / 1e3
    print(f"\nThe paper's 31,320 kWh per weekday, over the 22 weeks of May-September alone ({summer:,.0f} MWh), is "
          f"{summer / doe_hvac:.1f}x the benchmark's cooling + fans for the whole year.")


if __name__ == "__main__":
    main()
