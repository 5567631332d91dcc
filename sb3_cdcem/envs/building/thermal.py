"""Reduced-order thermal model and cooling plant of the DOE large office.

One typical floor is modelled as five zones (core, south, east, north, west), each with an air node
(air plus furnishings) and a mass node (floor slab, ceiling and walls), coupled to each other, to
the outdoors and between zones. The building is ``n_floors`` identical floors (12 above grade plus
the basement, taken as a typical floor): every energy figure is the floor's times ``n_floors``.

Per zone ``i`` (``T_a`` air, ``T_m`` mass, ``T_o`` outdoor dry bulb)::

    C_a dT_a/dt = G_a + H_win (T_o - T_a) + H_vent (T_o - T_a) + H_am (T_m - T_a)
                  + sum_j K_ij (T_j - T_a) - Q_cool + Q_heat
    C_m dT_m/dt = G_m + H_am (T_a - T_m) + H_wall (T_o - T_m)

``G_a`` and ``G_m`` are the convective and radiant/solar parts of the internal and solar gains,
``H_vent`` holds infiltration and (while the air handlers run) the outdoor-air stream. Ideal
thermostats meet the cooling load that holds ``T_a`` at the set-point, up to each zone's capacity, but
cooling-only VAV boxes pass at least their minimum flow of supply air while the air handlers run, so a
lightly loaded zone floats below its set-point; electric baseboards hold the heating set-point. The
building's humidity ratio is one node (people, infiltration, outdoor air, coil condensation).
The equations are integrated with explicit Euler
substeps; the cooling of a substep is the one that brings the air node to the set-point at its end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sb3_cdcem.envs.building import schedules
from sb3_cdcem.envs.building.comfort import dynamic_clothing
from sb3_cdcem.envs.building.weather import (
    EPWData,
    facade_irradiance,
    humidity_ratio,
    interpolate_hourly,
    solar_position,
    wet_bulb,
)

ZONES: tuple[str, ...] = ("core", "south", "east", "north", "west")
"""Zone order of every per-zone array."""

RHO_AIR = 1.2  # kg/m3
CP_AIR = 1006.0  # J/(kg K)
H_FG = 2.45e6  # J/kg, latent heat of condensation at coil conditions


@dataclass(frozen=True)
class BuildingParams:
    """Parameters of the reduced-order DOE large office (SI units; per m2 means per m2 of floor).

    Geometry, envelope and internal-gain densities are those of the DOE large office (REFERENCE
    section 9); plant and capacity figures are engineering estimates chosen for this model (see
    ``docs/building.md``).
    """

    # Geometry of one floor.
    length: float = 73.11  # south and north facades [m]
    width: float = 48.74  # east and west facades [m]
    perimeter_depth: float = 4.57  # [m]
    floor_height: float = 3.96  # floor to floor [m]
    ceiling_height: float = 2.74  # floor to ceiling, height of the interior partitions [m]
    n_floors: int = 13  # 12 floors + basement taken as typical floors
    # Envelope.
    wwr: float = 0.38
    u_window: float = 3.236  # W/(m2 K)
    shgc: float = 0.39
    u_wall: float = 0.6  # opaque facade, to the mass node [W/(m2 K)]
    u_roof: float = 0.36  # roof; one roof is spread over the n_floors floors' core zones
    u_partition: float = 10.0  # open-plan boundaries: partitions + air exchange [W/(m2 K) of boundary]
    ground_albedo: float = 0.2
    incidence_b0: float = 0.1  # ASHRAE incidence-angle modifier of the glazing, 1 - b0 (1/cos - 1)
    diffuse_transmission_factor: float = 0.9  # hemispherical average of the angle modifier
    # Thermal capacities and air-mass coupling (ISO 13790 "medium" construction).
    c_air: float = 16e3  # J/(m2 K)
    c_mass: float = 165e3  # J/(m2 K)
    h_air_mass: float = 9.5  # W/(m2 K)
    # Internal gains.
    lights: float = 10.76  # W/m2
    plug: float = 10.76  # W/m2
    people_density: float = 0.0538  # persons / m2
    people_heat: float = 120.0  # W/person (met 1.2)
    people_sensible_fraction: float = 0.6
    lights_radiant_fraction: float = 0.6
    plug_radiant_fraction: float = 0.5
    people_radiant_fraction: float = 0.5
    solar_to_mass_fraction: float = 0.7
    # Air exchange and moisture.
    infiltration: float = 3.02e-4  # m3/s per m2 of facade, with the air handlers off
    infiltration_fraction_hvac_on: float = 0.25
    oa_per_person: float = 2.5e-3  # m3/s (ASHRAE 62.1 office)
    oa_per_area: float = 3.0e-4  # m3/(s m2)
    indoor_rh: float = 50.0  # %, initial indoor humidity (at 24 C); the humidity ratio is then simulated
    moisture_capacity_multiplier: float = 1.0  # moisture storage of the zone air (EnergyPlus default 1)
    # Terminal capacities (sensible, per m2 of each zone: core, south, east, north, west).
    cooling_capacity: tuple[float, ...] = (58.0, 90.0, 100.0, 72.0, 105.0)
    heating_capacity: float = 60.0  # W/m2, electric baseboards
    # Air handlers (VAV, cooling-only boxes).
    supply_air_temp: float = 12.8  # C, lowest (design) supply-air temperature
    supply_air_temp_max: float = 15.6  # C, highest supply-air temperature of the warmest-zone reset
    design_zone_temp: float = 24.0  # C, for the design air flow
    fan_pressure: float = 2000.0  # Pa, supply + return fans, total pressure rise
    fan_efficiency: float = 0.55  # total (fan x motor x drive)
    min_flow_fraction: float = 0.3
    fan_curve: tuple[float, ...] = (0.0013, 0.1470, 0.9506, -0.0998)  # power fraction vs flow fraction
    # Chillers (two water-cooled centrifugal), pumps and towers.
    n_chillers: int = 2
    chiller_capacity: float = 2.3e6  # W each
    chiller_cop: float = 6.1  # at the reference condenser water temperature (ASHRAE 90.1-2004, >= 300 tons)
    chiller_eir_plr: tuple[float, ...] = (0.17149, 0.58775, 0.24086)  # power fraction vs part-load ratio
    chiller_min_plr: float = 0.2  # below it the chiller false-loads (hot-gas bypass)
    chiller_eir_slope: float = 0.025  # per K of condenser water above the reference
    condenser_reference: float = 29.4  # C
    tower_approach: float = 3.9  # K above the outdoor wet bulb
    condenser_min: float = 18.0  # C, lowest condenser water temperature
    chw_delta_t: float = 6.67  # K, chilled-water design temperature difference (flow of the primary pump)
    cw_delta_t: float = 5.6  # K, condenser-water design temperature difference
    pump_head: float = 179e3  # Pa, chilled- and condenser-water pumps (constant speed)
    pump_efficiency: float = 0.7  # total (impeller x motor)
    tower_fan_fraction: float = 0.0105  # tower fan power / design heat rejection (at full heat rejection)
    # Chiller plant on/off hysteresis, as fractions of one chiller's capacity.
    chiller_on_fraction: float = 0.10
    chiller_off_fraction: float = 0.05
    # Comfort inputs.
    radiant_air_weight: float = 0.5  # T_r = w T_a + (1 - w) T_m
    met: float = 1.2
    clo: float | str = "dynamic"  # [clo], or "dynamic": ASHRAE 55's predictive model from the 06:00 outdoor temperature
    air_speed: float = 0.1  # m/s

    def __post_init__(self) -> None:
        if len(self.cooling_capacity) != 5:
            raise ValueError(f"cooling_capacity needs 5 values (core, south, east, north, west), got "
                             f"{self.cooling_capacity}.")
        if self.n_floors < 1 or self.n_chillers < 1:
            raise ValueError("n_floors and n_chillers must be at least 1.")
        if not 0.0 <= self.chiller_off_fraction <= self.chiller_on_fraction:
            raise ValueError("Chiller hysteresis needs 0 <= chiller_off_fraction <= chiller_on_fraction.")
        if isinstance(self.clo, str):
            if self.clo != "dynamic":
                raise ValueError(f"clo must be a clothing insulation in clo (e.g. 0.5) or 'dynamic', got {self.clo!r}.")
        elif not self.clo > 0:
            raise ValueError(f"clo must be positive, got {self.clo}.")


@dataclass
class StepResult:
    """Result of one control step of the thermal model and plant (per-zone arrays have shape ``(5,)``).

    :param t_air: zone air temperatures at the end of the step [C]
    :param t_mass: zone mass temperatures at the end of the step [C]
    :param q_cool: mean sensible cooling per zone over the step, building level [W]
    :param q_heat: mean heating per zone over the step, building level [W]
    :param coil_load: cooling the chillers must supply (sensible + latent + fan heat) [W]
    :param fan_power: [W]
    :param heating_power: [W]
    :param w_in: building humidity ratio at the end of the step [kg/kg]
    """

    t_air: np.ndarray
    t_mass: np.ndarray
    q_cool: np.ndarray
    q_heat: np.ndarray
    coil_load: float
    fan_power: float
    heating_power: float
    w_in: float = float("nan")
    extra: dict = field(default_factory=dict)


class ReducedOrderOffice:
    """Five-zone, two-node-per-zone model of one floor, with its exogenous inputs over a year.

    The constructor precomputes, at ``steps_per_hour`` steps an hour over the whole weather year,
    every exogenous input (gains, outdoor conditions, schedules), so a control step only indexes arrays.
    Time index ``k`` is the step ``[k, k + 1)`` counted from 1 January 00:00; its inputs are the
    weather at the step's mid-point and the schedules of the hour it lies in.

    :param weather: hourly weather
    :param params: building parameters
    :param steps_per_hour: control steps per hour (6 for 10 minutes)
    """

    def __init__(self, weather: EPWData, params: BuildingParams | None = None, steps_per_hour: int = 6) -> None:
        if steps_per_hour < 1:
            raise ValueError(f"steps_per_hour must be >= 1, got {steps_per_hour}.")
        self.p = params or BuildingParams()
        self.weather = weather
        self.steps_per_hour = steps_per_hour
        self.step_seconds = 3600.0 / steps_per_hour
        self._build_network()
        self._precompute_inputs()

    # ------------------------------------------------------------------ network
    def _build_network(self) -> None:
        p = self.p
        d = p.perimeter_depth
        core_l, core_w = p.length - 2 * d, p.width - 2 * d
        self.area = np.array([core_l * core_w, (p.length + core_l) / 2 * d, (p.width + core_w) / 2 * d,
                              (p.length + core_l) / 2 * d, (p.width + core_w) / 2 * d])
        facade_len = np.array([0.0, p.length, p.width, p.length, p.width])
        facade_area = facade_len * p.floor_height
        self.window_area = p.wwr * facade_area
        self.facade_area = facade_area
        self.facade_azimuth = np.array([180.0, 90.0, 0.0, 270.0])  # south, east, north, west normals
        self.c_a = p.c_air * self.area
        self.c_m = p.c_mass * self.area
        self.h_am = p.h_air_mass * self.area
        self.h_win = p.u_window * self.window_area
        self.h_wall = p.u_wall * (1.0 - p.wwr) * facade_area
        self.h_wall[0] = p.u_roof * p.length * p.width / p.n_floors  # roof share, on the core's mass
        # Inter-zone conductances (Laplacian matrix K: (K @ T)_i = sum_j K_ij (T_j - T_i)).
        k = np.zeros((5, 5))
        core_side = np.array([0.0, core_l, core_w, core_l, core_w]) * p.ceiling_height * p.u_partition
        corner = np.sqrt(2.0) * d * p.ceiling_height * p.u_partition
        for i in range(1, 5):
            k[0, i] = k[i, 0] = core_side[i]
            j = 1 + i % 4  # neighbouring perimeter zone
            k[i, j] = k[j, i] = corner
        self.k_matrix = k - np.diag(k.sum(axis=1))
        self.q_cool_max = np.asarray(self.p.cooling_capacity) * self.area
        self.q_heat_max = p.heating_capacity * self.area
        dt_design = p.design_zone_temp - p.supply_air_temp
        self.design_flow = self.q_cool_max / (RHO_AIR * CP_AIR * dt_design)  # m3/s per zone (one floor)
        self.design_conductance = RHO_AIR * CP_AIR * self.design_flow  # W/K per zone at design flow
        self.fan_design_power = self.design_flow.sum() * p.fan_pressure / p.fan_efficiency  # one floor
        self.oa_flow = p.oa_per_person * p.people_density * self.area + p.oa_per_area * self.area  # m3/s
        self.infiltration_flow = p.infiltration * facade_area  # m3/s, air handlers off

    # ------------------------------------------------------------------ inputs
    def _precompute_inputs(self) -> None:
        p, w, sph = self.p, self.weather, self.steps_per_hour
        n = w.n_hours * sph
        self.n_steps_year = n
        k = np.arange(n)
        day = k // (24 * sph)
        self.hour_of_day = (k % (24 * sph)) / sph  # at the step's start
        self.weekday = (w.start_weekday + day) % 7
        self.day_index = day
        self.t_out = interpolate_hourly(w.dry_bulb, sph, 0.0)
        self.rh_out = np.clip(interpolate_hourly(w.rel_humidity, sph, 0.0), 0.0, 100.0)
        self.dew_point = interpolate_hourly(w.dew_point, sph, 0.0)
        self.pressure = interpolate_hourly(w.pressure, sph, 0.0)
        self.ghi = np.maximum(interpolate_hourly(w.ghi, sph, 0.5), 0.0)
        dni = np.maximum(interpolate_hourly(w.dni, sph, 0.5), 0.0)
        dhi = np.maximum(interpolate_hourly(w.dhi, sph, 0.5), 0.0)
        self.w_out = humidity_ratio(self.dew_point, self.pressure)
        self.t_wb = wet_bulb(self.t_out, self.rh_out)
        mid_hour = self.hour_of_day + 0.5 / sph
        zen, az = solar_position(day + 1.0, mid_hour, w.latitude, w.longitude, w.time_zone)
        sun_up = zen < np.pi / 2
        # EPW beam data can be nonzero with the computed sun just below the horizon: drop it then.
        dni = np.where(sun_up, dni, 0.0)
        beam, diff, cos_inc = facade_irradiance(dni, dhi, self.ghi, zen, az, self.facade_azimuth, p.ground_albedo)
        iam = np.clip(1.0 - p.incidence_b0 * (1.0 / np.maximum(cos_inc, 1e-3) - 1.0), 0.0, 1.0)
        transmitted = p.shgc * (beam * iam + p.diffuse_transmission_factor * diff)  # W/m2 of glass, T x 4
        solar = np.zeros((n, 5))
        solar[:, 1:] = transmitted * self.window_area[None, 1:]
        self.solar_gain = solar  # W per zone, one floor
        self.occupancy = schedules.lookup(schedules.OCCUPANCY, self.weekday, self.hour_of_day)
        if isinstance(p.clo, str):  # "dynamic": each day's clothing from that day's 06:00 outdoor temperature
            t_6am = self.t_out[np.minimum(day * 24 * sph + 6 * sph, n - 1)]
            self.clothing = dynamic_clothing(t_6am)
        else:
            self.clothing = np.full(n, float(p.clo))
        light = schedules.lookup(schedules.LIGHTS, self.weekday, self.hour_of_day)
        equip = schedules.lookup(schedules.EQUIPMENT, self.weekday, self.hour_of_day)
        self.available = schedules.lookup(schedules.HVAC_AVAILABLE, self.weekday, self.hour_of_day)
        self.nsu_setpoint = schedules.lookup(schedules.COOLING_SETPOINT, self.weekday, self.hour_of_day)
        self.heating_setpoint = schedules.lookup(schedules.HEATING_SETPOINT, self.weekday, self.hour_of_day)
        a = self.area[None, :]
        people_sens = (self.occupancy * p.people_density * p.people_heat * p.people_sensible_fraction)[:, None] * a
        lights_w = (light * p.lights)[:, None] * a
        plug_w = (equip * p.plug)[:, None] * a
        self.gain_air = ((1 - p.lights_radiant_fraction) * lights_w + (1 - p.plug_radiant_fraction) * plug_w
                         + (1 - p.people_radiant_fraction) * people_sens + (1 - p.solar_to_mass_fraction) * solar)
        self.gain_mass = (p.lights_radiant_fraction * lights_w + p.plug_radiant_fraction * plug_w
                          + p.people_radiant_fraction * people_sens + p.solar_to_mass_fraction * solar)
        # Infiltration conductance per zone [W/K] (reduced while the air handlers pressurise the building).
        inf = self.infiltration_flow[None, :] * np.where(self.available > 0, p.infiltration_fraction_hvac_on,
                                                          1.0)[:, None]
        self.h_air_out = RHO_AIR * CP_AIR * inf + self.h_win[None, :]
        # Moisture: people's latent gain [kg/s per floor] and the saturated coil-leaving humidity ratio.
        people_latent_w = self.occupancy * p.people_density * p.people_heat * (1 - p.people_sensible_fraction)
        self.people_moisture = people_latent_w * float(self.area.sum()) / H_FG
        self.w_initial = float(saturation_humidity_ratio(24.0, 101325.0) * p.indoor_rh / 100.0)
        self.infiltration_now = self.infiltration_flow.sum() * np.where(
            self.available > 0, p.infiltration_fraction_hvac_on, 1.0)  # m3/s per floor
        self.air_volume = float(self.area.sum()) * p.ceiling_height * p.moisture_capacity_multiplier  # per floor
        self.min_flow = p.min_flow_fraction * self.design_flow  # m3/s per zone
        self.oa_fraction = min(self.oa_flow.sum() / self.min_flow.sum(), 1.0)  # at minimum flow
        self.condenser_temp = np.maximum(self.t_wb + p.tower_approach, p.condenser_min)
        # Lights and plug loads of the building [W] (not HVAC; reported for the total building electricity).
        self.lights_plug_power = p.n_floors * (light * p.lights + equip * p.plug) * float(self.area.sum())
        # Constant-speed primary pumps per running chiller: design flow x head / efficiency [W].
        q = p.chiller_capacity
        self.chw_pump_power = q / (1000.0 * 4186.0 * p.chw_delta_t) * p.pump_head / p.pump_efficiency
        self.cw_pump_power = (q * (1.0 + 1.0 / p.chiller_cop) / (1000.0 * 4186.0 * p.cw_delta_t) * p.pump_head
                              / p.pump_efficiency)
        self.tower_fan_power = p.tower_fan_fraction * q * (1.0 + 1.0 / p.chiller_cop)

    # ------------------------------------------------------------------ dynamics
    def fan_power(self, flow_fraction: float) -> float:
        """Electric power of the building's supply and return fans [W].

        :param flow_fraction: total air flow as a fraction of the design flow
        :return: power [W]
        """
        c = self.p.fan_curve
        f = flow_fraction
        return self.p.n_floors * self.fan_design_power * (c[0] + f * (c[1] + f * (c[2] + f * c[3])))

    def step(self, k: int, t_air: np.ndarray, t_mass: np.ndarray, setpoint: np.ndarray, substeps: int,
             cooling: bool = True, w_in: float | None = None) -> StepResult:
        """Integrate one control step.

        With ``cooling=True`` (chilled water available) the air handlers, while scheduled, supply air at the fixed
        supply-air temperature to cooling-only VAV boxes: each box takes the flow that holds its zone at the
        cooling set-point, but never less than the minimum flow, so a zone whose load is below the minimum flow's
        cooling floats below its set-point (the dead band) down to the heating set-point, which electric
        baseboards hold. Outside the scheduled hours a night cycle supplies the flow the zones' cooling needs
        (no outdoor air, no minimum flow). With ``cooling=False`` (chillers off) the scheduled air handlers supply
        uncooled mixed air plus fan heat at minimum flow. The coil removes the sensible load and the moisture that
        condenses when the mixed air is cooled to the saturated supply-air state; the building's humidity ratio is
        one well-mixed node (people's latent gains, infiltration, outdoor air, coil dehumidification).

        :param k: time index (step of the year; wrapped modulo the year)
        :param t_air: zone air temperatures [C], shape ``(5,)``
        :param t_mass: zone mass temperatures [C], shape ``(5,)``
        :param setpoint: zone cooling set-points [C], shape ``(5,)``
        :param substeps: Euler substeps per control step
        :param cooling: whether chilled water is available
        :param w_in: indoor humidity ratio at the step's start [kg/kg] (``None``: the initial indoor humidity)
        :return: the state at the end of the step and the step-mean loads and air-side powers
        """
        k = k % self.n_steps_year
        p = self.p
        w0 = self.w_initial if w_in is None else float(w_in)
        dt = self.step_seconds / substeps
        to = self.t_out[k]
        g_a, g_m = self.gain_air[k], self.gain_mass[k]
        h_ao = self.h_air_out[k]
        hsp = self.heating_setpoint[k]
        available = self.available[k] > 0
        ca_dt = self.c_a / dt
        ta, tm = t_air, t_mass
        # Warmest-zone supply-air reset (EnergyPlus SetpointManager:Warmest): the warmest supply temperature
        # with which every zone's predicted sensible load (at its set-point, from the step's start state) is
        # met at its design flow, within [supply_air_temp, supply_air_temp_max].
        sp = np.asarray(setpoint, dtype=np.float64)
        q_pred = g_a + h_ao * (to - sp) + self.h_am * (tm - sp) + self.k_matrix @ sp
        t_sa = float(np.clip(np.min(sp - q_pred / self.design_conductance), p.supply_air_temp,
                             max(p.supply_air_temp_max, p.supply_air_temp)))
        qc_sum = np.zeros(5)
        qh_sum = np.zeros(5)
        ta_sum = np.zeros(5)
        # Minimum-flow conductance of the VAV boxes [W/K] (chilled supply air while the air handlers run).
        h_min = RHO_AIR * CP_AIR * self.min_flow if (cooling and available) else None
        # Uncooled supply air (chillers off, air handlers scheduled): mixed air + fan heat at minimum flow.
        supply_off = (not cooling) and available
        if supply_off:
            h_sup = RHO_AIR * CP_AIR * self.min_flow
            w_ret = self.min_flow / self.min_flow.sum()
            x = self.oa_fraction
            dt_fan = self.fan_power(p.min_flow_fraction) / p.n_floors / (RHO_AIR * CP_AIR * self.min_flow.sum())
        for _ in range(substeps):
            q_other = g_a + h_ao * (to - ta) + self.h_am * (tm - ta) + self.k_matrix @ ta
            if supply_off:
                t_sup = (1.0 - x) * float(w_ret @ ta) + x * to + dt_fan
                q_other = q_other + h_sup * (t_sup - ta)
            ta_free = ta + q_other / ca_dt
            if h_min is not None:
                # Cooling that holds the set-point, at least the minimum flow's (implicit in the end temperature).
                q_min = np.maximum(h_min * (ta_free - t_sa) / (1.0 + h_min / ca_dt), 0.0)
                qc = np.minimum(np.maximum(ca_dt * (ta_free - setpoint), q_min), np.maximum(self.q_cool_max, q_min))
            elif cooling:
                qc = np.clip(ca_dt * (ta_free - setpoint), 0.0, self.q_cool_max)
            else:
                qc = np.zeros(5)
            ta_cooled = ta_free - qc / ca_dt
            qh = np.clip(ca_dt * (hsp - ta_cooled), 0.0, self.q_heat_max)
            tm = tm + (g_m + self.h_am * (ta - tm) + self.h_wall * (to - tm)) * (dt / self.c_m)
            ta = ta_cooled + qh / ca_dt
            qc_sum += qc
            qh_sum += qh
            ta_sum += ta
        qc_mean = qc_sum / substeps
        qh_mean = qh_sum / substeps
        ta_mean = ta_sum / substeps
        nf = p.n_floors
        demand = float(qc_mean.sum()) * nf
        fan = 0.0
        coil = 0.0
        latent = 0.0
        w_out = float(self.w_out[k])
        v_sup = 0.0  # supply air flow through the zones [m3/s per floor]
        w_sup_target: float | None = w0  # humidity ratio of the supply air (None: uncooled mixed air)
        x_sup = 0.0  # outdoor-air fraction of the supply air
        if cooling and (available or demand > 0.0):
            # VAV boxes: the flow that meets the sensible load at the supply-air temperature, at least the
            # minimum flow while scheduled (a night cycle runs at the flow the load needs).
            dt_air = np.maximum(ta_mean - t_sa, 1.0)
            v_min = self.min_flow if available else np.zeros(5)
            flow = np.clip(qc_mean / (RHO_AIR * CP_AIR * dt_air), v_min, self.design_flow)
            v = float(flow.sum())
            fan = self.fan_power(v / float(self.design_flow.sum()))
            v_oa = min(float(self.oa_flow.sum()), v) if available else 0.0
            x = v_oa / v
            t_ret = float(flow @ ta_mean) / v
            w_mix = (1.0 - x) * w0 + x * w_out
            w_sa = min(w_mix, float(saturation_humidity_ratio(t_sa, self.pressure[k])))
            oa_sensible = RHO_AIR * CP_AIR * v_oa * (to - t_ret)
            latent = RHO_AIR * v * (w_mix - w_sa) * H_FG
            coil = max(demand + nf * (oa_sensible + latent) + fan, 0.0)
            v_sup = v
            w_sup_target = w_sa if w_mix > w_sa else None  # None: no condensation, supply = mixed air
            x_sup = x
        elif supply_off:
            fan = self.fan_power(p.min_flow_fraction)
            v_sup = float(self.min_flow.sum())
            w_sup_target = None
            x_sup = self.oa_fraction
        # Building humidity ratio (one node per floor, exact over the step): rho Vol dw/dt = A - B w.
        v_inf = float(self.infiltration_now[k])
        a_lin = self.people_moisture[k] + RHO_AIR * v_inf * w_out
        b_lin = RHO_AIR * v_inf
        if v_sup > 0.0:
            if w_sup_target is None:  # supply = mixed air: only the outdoor-air part exchanges moisture
                a_lin += RHO_AIR * v_sup * x_sup * w_out
                b_lin += RHO_AIR * v_sup * x_sup
            else:
                a_lin += RHO_AIR * v_sup * w_sup_target
                b_lin += RHO_AIR * v_sup
        decay = np.exp(-b_lin * self.step_seconds / (RHO_AIR * self.air_volume))
        w_end = a_lin / b_lin + (w0 - a_lin / b_lin) * decay
        return StepResult(t_air=ta, t_mass=tm, q_cool=nf * qc_mean, q_heat=nf * qh_mean, coil_load=coil,
                          fan_power=fan, heating_power=nf * float(qh_mean.sum()), w_in=float(w_end),
                          extra={"demand": demand, "latent": nf * latent, "supply_air_temp": t_sa})

    def indoor_rh(self, t_air: np.ndarray, w_in: float) -> np.ndarray:
        """Relative humidity of the zones [%] from the building's humidity ratio.

        :param t_air: zone air temperatures [C], shape ``(5,)``
        :param w_in: humidity ratio [kg/kg]
        :return: shape ``(5,)``
        """
        pw = w_in * 101325.0 / (0.621945 + w_in)
        return np.clip(100.0 * pw / _saturation_pressure(t_air), 0.0, 100.0)

    def chiller_power(self, k: int, load: float) -> tuple[float, float, float, int]:
        """Electric power of the chillers, pumps and tower fans meeting a coil load.

        Chillers are staged: the lead chiller alone up to its capacity, then both share the load.

        :param k: time index
        :param load: cooling load [W]
        :return: ``(chiller, pumps, tower)`` power [W] and the number of chillers running
        """
        p = self.p
        if load <= 0.0:
            return 0.0, 0.0, 0.0, 0
        n_on = int(min(p.n_chillers, np.ceil(load / p.chiller_capacity)))
        plr = min(load / (n_on * p.chiller_capacity), 1.0)
        plr_eff = max(plr, p.chiller_min_plr)
        a = p.chiller_eir_plr
        eir_t = max(1.0 + p.chiller_eir_slope * (self.condenser_temp[k % self.n_steps_year] - p.condenser_reference),
                    0.5)
        chiller = n_on * p.chiller_capacity / p.chiller_cop * eir_t * (a[0] + plr_eff * (a[1] + plr_eff * a[2]))
        pumps = n_on * (self.chw_pump_power + self.cw_pump_power)
        rejected = min(load, n_on * p.chiller_capacity) + chiller
        rejected_design = n_on * p.chiller_capacity * (1.0 + 1.0 / p.chiller_cop)
        tower = n_on * self.tower_fan_power * min(rejected / rejected_design, 1.0) ** 3
        return chiller, pumps, tower, n_on


def _saturation_pressure(t: np.ndarray | float) -> np.ndarray:
    """Saturation vapour pressure over water [Pa] (Magnus formula, as in ``weather.humidity_ratio``)."""
    t = np.asarray(t, dtype=np.float64)
    return 610.94 * np.exp(17.625 * t / (t + 243.04))


def saturation_humidity_ratio(t: np.ndarray | float, pressure: np.ndarray | float) -> np.ndarray:
    """Humidity ratio of saturated air [kg/kg].

    :param t: temperature [C], any shape
    :param pressure: pressure [Pa], broadcastable with ``t``
    :return: broadcast shape
    """
    pws = _saturation_pressure(t)
    return 0.621945 * pws / (np.asarray(pressure, dtype=np.float64) - pws)
