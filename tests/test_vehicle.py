"""The car: TOML loading and validation, and the spatial-domain dynamics at one point."""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pytest

from lapmodel.errors import InputError
from lapmodel.vehicle import G, build_node_model, load_vehicle, load_vehicle_file

SHIPPED = (resources.files("lapmodel") / "data" / "vehicles" / "inmotion.toml").read_text()


def test_default_car_has_the_sourced_values():
    vp = load_vehicle()
    assert vp.name == "inmotion"
    assert vp.battery_capacity_kwh == 29.2
    assert vp.mass == 1430.0
    assert vp.motor_power_max == pytest.approx(328e3)
    assert vp.drive_force_max == pytest.approx(1040 * 3.6 / 0.34)
    assert vp.regen_force_max == pytest.approx(0.5 * vp.drive_force_max)
    assert vp.aero_interaction == {}


def test_aero_interaction_table_is_kept_raw(tmp_path):
    path = tmp_path / "car.toml"
    path.write_text(SHIPPED + "\n[aero_interaction]\nk_drag = 0.35\nl_drag_m = 20.0\n")
    vp = load_vehicle_file(path)
    assert vp.aero_interaction == {"k_drag": 0.35, "l_drag_m": 20.0}
    assert load_vehicle(str(path)).aero_interaction["k_drag"] == 0.35


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda t: t.replace("mass_kg = 1430.0", "mass_kg = -3.0"), "car.mass_kg"),
        (lambda t: t.replace("mass_kg = 1430.0", 'mass_kg = "heavy"'), "car.mass_kg"),
        (lambda t: t.replace("cda_m2 = 0.90\n", ""), "aero.cda_m2: missing"),
        (lambda t: t.replace("[tyres]", "[tyres]\ngrip_bonus = 2.0"), "tyres.grip_bonus: unknown key"),
        (lambda t: t + "\n[engine]\nhp = 3\n", "engine: unknown section"),
        (lambda t: t.replace("mu0 = 1.55", "mu0 = "), "not valid TOML"),
        (lambda t: t.replace('name = "inmotion"', "name = 3"), "car.name"),
        (lambda t: t.replace("front_weight_fraction = 0.45", "front_weight_fraction = 1.5"), "front_weight_fraction"),
        (lambda t: t.replace("mass_kg = 1430.0", "mass_kg = nan"), "car.mass_kg: must be finite, got nan"),
        (lambda t: "\x00\xff" + t, "not valid TOML"),
    ],
)
def test_malformed_vehicle_file_names_file_and_field(tmp_path, edit, needle):
    path = tmp_path / "bad.toml"
    path.write_text(edit(SHIPPED))
    with pytest.raises(InputError) as info:
        load_vehicle_file(path)
    assert needle in str(info.value)
    assert "bad.toml" in str(info.value)


def test_unknown_car_and_missing_file():
    with pytest.raises(InputError, match="unknown car 'nowhere'"):
        load_vehicle("nowhere")
    with pytest.raises(InputError, match="cannot read"):
        load_vehicle_file("/nonexistent/car.toml")


def _eval(fn, x, u, trk=(0.0, 0.0, 0.0), fac=(1.0, 1.0)):
    out = fn(np.array(x, float), np.array(u, float), np.array(trk, float), np.array(fac, float))
    out = out if isinstance(out, tuple) else (out,)
    return [np.asarray(o).ravel() for o in out]


def test_coasting_on_a_straight_decelerates_by_drag_and_rolling():
    vp = load_vehicle()
    model = build_node_model(vp)
    v = 50.0
    (rates,) = _eval(model.rates, [v, 0, 0, 0, 0], [0, 0, 0, 0])
    drag = 0.5 * vp.air_density * vp.cda * v**2
    roll = vp.rolling_resistance * (vp.mass * G + 0.5 * vp.air_density * vp.cla * v**2)
    assert rates[0] == pytest.approx(-(drag + roll) / (vp.mass * v))  # dv/ds = a / v
    assert rates[3] == pytest.approx(1 / v)  # dt/ds
    assert rates[1] == 0 and rates[2] == 0
    # iron losses only: de/ds = gamma v^2 (1 + R/V^2 P) / v / E_cap
    p = vp.loss_gamma * v**2
    assert rates[4] == pytest.approx((p + vp.battery_loss_coeff * p**2) / v / vp.battery_capacity_j)


def test_drag_factor_scales_drag_and_down_factor_scales_load():
    vp = load_vehicle()
    model = build_node_model(vp)
    a = _eval(model.rates, [60, 0, 0, 0, 0], [0, 0, 0, 0], fac=(1.0, 1.0))[0][0]
    b = _eval(model.rates, [60, 0, 0, 0, 0], [0, 0, 0, 0], fac=(0.5, 1.0))[0][0]
    assert b > a  # less drag, less deceleration
    fz_f1, fz_r1 = _eval(model.signals, [60, 0, 0, 0, 0], [0, 0, 0, 0], fac=(1.0, 1.0))[3:5]
    fz_f2, fz_r2 = _eval(model.signals, [60, 0, 0, 0, 0], [0, 0, 0, 0], fac=(1.0, 0.5))[3:5]
    down = 0.5 * vp.air_density * vp.cla * 60**2
    assert (fz_f1 + fz_r1 - fz_f2 - fz_r2)[0] == pytest.approx(0.5 * down)
    f_drag, f_roll = _eval(model.signals, [60, 0, 0, 0, 0], [0, 0, 0, 0], fac=(0.5, 1.0))[5:7]
    assert f_drag[0] == pytest.approx(0.5 * 0.5 * vp.air_density * vp.cda * 60**2)
    assert f_roll[0] == pytest.approx(vp.rolling_resistance * (vp.mass * G + down))


def test_steady_left_turn_on_the_centreline_keeps_the_heading():
    vp = load_vehicle()
    model = build_node_model(vp)
    v, kappa = 30.0, 1 / 80
    f_lat = vp.mass * v**2 * kappa
    (rates,) = _eval(model.rates, [v, 0, 0, 0, 0], [0, 0, 0, f_lat], trk=(kappa, 0, 0))
    assert rates[2] == pytest.approx(0.0, abs=1e-12)
    # banked: the tyres need only m (v^2 kappa cos(phi) - g sin(phi)) (phys-params sec. 7)
    phi = math.radians(15)
    f_bank = vp.mass * (v**2 * kappa * math.cos(phi) - G * math.sin(phi))
    (rates,) = _eval(model.rates, [v, 0, 0, 0, 0], [0, 0, 0, f_bank], trk=(kappa, phi, 0))
    assert rates[2] == pytest.approx(0.0, abs=1e-12)


def test_offset_and_heading_kinematics():
    model = build_node_model(load_vehicle())
    kappa, y, psi, v = 0.01, 2.0, 0.1, 40.0
    (rates,) = _eval(model.rates, [v, y, psi, 0, 0], [0, 0, 0, 0], trk=(kappa, 0, 0))
    assert rates[1] == pytest.approx((1 - kappa * y) * math.tan(psi))
    assert rates[3] == pytest.approx((1 - kappa * y) / (v * math.cos(psi)))
    assert rates[2] == pytest.approx(-kappa)  # no lateral force: straight path, centreline turns


def test_braking_moves_load_forward_and_slope_costs_speed():
    vp = load_vehicle()
    model = build_node_model(vp)
    fz_f0, fz_r0 = _eval(model.signals, [40, 0, 0, 0, 0], [0, 0, 0, 0])[3:5]
    fz_f1, fz_r1 = _eval(model.signals, [40, 0, 0, 0, 0], [0, 8000, 2000, 0])[3:5]
    shift = vp.cg_height / vp.wheelbase * 10000
    assert (fz_f1 - fz_f0)[0] == pytest.approx(shift)
    assert (fz_r0 - fz_r1)[0] == pytest.approx(shift)
    flat = _eval(model.rates, [40, 0, 0, 0, 0], [0, 0, 0, 0])[0][0]
    uphill = _eval(model.rates, [40, 0, 0, 0, 0], [0, 0, 0, 0], trk=(0, 0, 0.05))[0][0]
    assert uphill < flat - 0.9 * G * math.sin(0.05) / 40


def test_grip_and_power_ratios():
    vp = load_vehicle()
    model = build_node_model(vp)
    grip_f, grip_r, power = _eval(model.limits, [40, 0, 0, 0, 0], [5000, 0, 0, 0])
    assert grip_f[0] == 0.0 and 0 < grip_r[0] < 1
    assert power[0] == pytest.approx(5000 * 40 / vp.motor_power_max)
    # regenerating returns energy to the battery, minus losses
    regen = _eval(model.rates, [40, 0, 0, 0, 0], [-4000, 0, 0, 0])[0][4]
    assert -4000 * 40 / 40 / vp.battery_capacity_j < regen < 0
