"""A grain sliding on a moving wall (docs/physics.md, contact law; docs/physics.md, walls; docs/commands.md): rotations blocked, it starts at rest
on the wall, which moves under it at 0.5 m/s, far above the slip speed μ m g/γ_t ≈ 1e-4 m/s
where the regularized Coulomb law turns viscous. It therefore feels exactly μ F_n = μ m g
along the slip and accelerates at μ g along the wall velocity Ω ẑ × r."""

import numpy as np
import pytest

from drumdem import validate as V

G = 9.81


@pytest.mark.parametrize("check, wall", [(V.check_slide_plate, "plate"),
                                         (V.check_slide_cylinder, "cylinder")])
def test_sliding_acceleration_is_mu_g(check, wall):
    rec = check()
    assert rec["name"] == f"slide_{wall}_accel" and rec["unit"] == "m/s²"
    assert rec["expected"] == pytest.approx(0.3 * G, rel=1e-12)
    assert abs(rec["measured"] - 0.3 * G) / (0.3 * G) < 1e-2
    assert rec["slip_min"] > 100 * rec["slip_viscous"]      # it really slid all along
    assert rec["pass"]


@pytest.mark.parametrize("wall", ["plate", "cylinder"])
@pytest.mark.parametrize("mu", [0.1, 0.5])
def test_sliding_acceleration_is_proportional_to_the_wall_mu(wall, mu):
    res = V.slide(wall, mu=mu)
    assert abs(res["accel"] - mu * G) / (mu * G) < 1e-2


def test_frictionless_plate_does_not_drag():
    # μ_plate = 0 (Fig. 2b): no tangential force at all, the grain stays where it is.
    res = V.slide("plate", mu=0.0)
    v = np.array(res["velocity_end"])
    assert res["max_tangential_speed"] == 0.0
    assert np.all(v[:2] == 0.0)


@pytest.mark.parametrize("sign", [1, -1], ids=["ccw", "cw"])
def test_cylinder_drags_along_omega_z_cross_r(sign):
    # At the bottom r = −R ŷ, so Ω ẑ × r = +Ω R x̂: a drum turning counter-clockwise
    # (Ω > 0, seen from +z) drags the grain towards +x, lifting the bed on the x > 0 side.
    res = V.slide("cylinder", omega=sign * 1.0)
    a = np.array(res["accel_vector"])
    assert res["direction"] == pytest.approx([sign, 0.0, 0.0])
    assert sign * a[0] == pytest.approx(0.3 * G, rel=1e-2)
    assert abs(a[1]) < 1e-2 * abs(a[0]) and a[2] == 0.0
    assert sign * res["velocity_end"][0] > 0


@pytest.mark.parametrize("sign", [1, -1], ids=["ccw", "cw"])
def test_plate_drags_along_omega_z_cross_r(sign):
    # The grain sits at r = ρ0 x̂ on the plate z = 0: Ω ẑ × r = Ω ρ0 ŷ.
    res = V.slide("plate", omega=sign * 10.0)
    a = np.array(res["accel_vector"])
    assert res["direction"] == pytest.approx([0.0, sign, 0.0])
    assert sign * a[1] == pytest.approx(0.3 * G, rel=1e-2)
    assert abs(a[0]) < 1e-2 * abs(a[1]) and abs(a[2]) < 1e-9
    assert sign * res["velocity_end"][1] > 0


def test_sliding_grain_keeps_its_equilibrium_overlap():
    # Vertical balance is untouched by friction: F_n = m g, δ = m g/k_n throughout.
    res = V.slide("plate")
    m = V.grain_mass(V.D)
    overlap_end = V.D / 2 - res["position_end"][2]
    assert overlap_end == pytest.approx(m * G / 4e4, rel=1e-6)
    assert abs(res["velocity_end"][2]) < 1e-9
