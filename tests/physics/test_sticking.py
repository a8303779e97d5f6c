"""The viscous tangential branch stays stable at every accepted stiffness (docs/physics.md, time integration).

One explicit step multiplies a contact's slip by (1 − c γ_t dt/m_eff), c = 7/2 for two
spheres or a sphere on a wall with rotations free. The tests check the bound as recorded,
the slip cap (γ_t → min(γ_t, m_eff/(c dt))) as the engine applies it, the dt rule that keeps
γ_t instead, and — physically — that a contact loaded below μF_n sticks with a smooth,
single-signed force at s = 1 and at s = 0.01, where the uncapped law flips ±μF_n."""
import math

import numpy as np
import pytest

from drumdem import _drumdem as E
from drumdem import validate as V
from drumdem.config import RunConfig
from drumdem.errors import InputError


def test_factor_is_seven_halves_gamma_dt_over_meff():
    # small–small pair: m_eff = m_s/2 = 4.096e-5 kg; s = 0.01, dt = t_c,min/50 = 2.05e-5 s
    assert E.viscous_slip_factor(5.0, 4.096e-5, 2.0501e-5) == pytest.approx(8.759, rel=1e-3)
    assert E.slip_stop_gamma(4.096e-5, 2.0501e-5) * 3.5 * 2.0501e-5 == pytest.approx(4.096e-5)
    assert E.capped_gamma_t(5.0, 4.096e-5, 2.0501e-6) == 5.0   # below the bound: unchanged


@pytest.mark.parametrize("stiffness, capped", [(1.0, False), (0.1, True), (0.01, True)])
def test_derived_table_and_engine_agree(stiffness, capped):
    cfg = RunConfig({"drum": {"R_over_d": 5, "L_over_d": 3}, "time": {"stiffness": stiffness}})
    table = cfg.derived()["tangential"]
    assert table["ss"]["factor"] == pytest.approx(0.876 / math.sqrt(stiffness), rel=2e-3)
    assert table["ss"]["capped"] is capped
    for row in table.values():
        assert row["factor_used"] <= 1.0 + 1e-12
    sim = E.Simulation(cfg.sim_params(threads=1))
    r = np.array([0.004, 0.0032])
    sim.add_particles(np.array([[0, 0, 0.01], [0.01, 0, 0.01]]), r, np.array([0, 1], np.uint8))
    used = sim.effective_gamma_t()
    for name in ("dd", "ds", "ss"):
        assert used[name] == pytest.approx(table[name]["gamma_t_used"], rel=1e-13)
    for g in ("d", "s"):
        assert used[f"{g}_cylinder"] == pytest.approx(table[f"{g}_cylinder"]["gamma_t_used"], rel=1e-13)
        assert used[f"{g}_plate_bottom"] == pytest.approx(table[f"{g}_plates"]["gamma_t_used"], rel=1e-13)


def test_dt_rule_keeps_gamma_t_and_refuses_an_unstable_dt():
    cfg = RunConfig({"time": {"stiffness": 0.01, "tangential_bound": "dt"}})
    assert cfg.dt() == pytest.approx(cfg.dt_tangential())
    assert max(r["factor_used"] for r in cfg.tangential_table().values()) == pytest.approx(1.0)
    assert not any(r["capped"] for r in cfg.tangential_table().values())
    with pytest.raises(InputError) as e:
        RunConfig({"time": {"stiffness": 0.01, "tangential_bound": "dt", "dt": 2e-5}})
    assert "time.dt" in str(e.value) and "7/2" in str(e.value)
    with pytest.raises(InputError):
        RunConfig({"time": {"tangential_bound": "none"}})


def test_cap_leaves_the_paper_stiffness_bit_identical():
    """At s = 1 and the automatic dt every factor is below 1: the cap changes nothing."""
    runs = []
    for cap in (True, False):
        cfg = RunConfig({"drum": {"R_over_d": 5, "L_over_d": 3}, "time": {"stiffness": 1.0}})
        p = cfg.sim_params(threads=1)
        p.slip_cap = cap
        p.omega = 1.0
        sim = E.Simulation(p)
        kinds = (np.arange(120) % 2).astype(np.uint8)
        sim.insert_random(np.where(kinds == 0, 0.004, 0.0032), kinds, 3, 2000, 0.0)
        sim.step(3000)
        runs.append((sim.positions(), sim.velocities(), sim.angular_velocities()))
    for a, b in zip(*runs):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("stiffness", V.STICK_STIFFNESS)
def test_rolling_grain_sticks(stiffness):
    rec = V.check_stick_rolling(stiffness)
    assert rec["pass"], rec
    assert rec["flips"] == 0 and rec["relative_error"] < 1e-6
    if stiffness == 0.01:   # the uncapped explicit law flips ±μF_n almost every step
        assert rec["flips_without_cap"] > 1000
        assert rec["force_range_without_cap"][0] == pytest.approx(-rec["coulomb"], rel=1e-6)


@pytest.mark.parametrize("stiffness", V.STICK_STIFFNESS)
def test_pinned_grain_holds_half_its_weight_per_plate(stiffness):
    rec = V.check_stick_pinned(stiffness)
    assert rec["pass"], rec
    # the slip creeps at (m g/2)/γ_t,used: the physical price of the cap
    assert rec["slip_max"] == pytest.approx(rec["expected"] / rec["gamma_t_used"], rel=1e-3)
    if stiffness == 0.01:   # uncapped: a limit cycle up to the Coulomb cap, wrong mean force
        assert rec["force_range_without_cap"][1] == pytest.approx(rec["coulomb"], rel=1e-6)


def test_heap_at_rest_does_not_chatter():
    rec = V.check_stick_heap(0.01)
    assert rec["pass"], rec
    assert rec["sliding_fraction_without_cap"] > 2 * rec["sliding_fraction"]


def test_validate_lists_the_sticking_checks():
    names = [n for n, _ in V.CHECKS]
    for s in ("1", "0.01"):
        for check in ("stick_rolling_plate", "stick_pinned_plates", "stick_heap"):
            assert f"{check}_s{s}" in names
