"""Physics checks of the native engine (``./drumdem validate``, docs/commands.md).

Every check returns a record ``{"name", "measured", "expected", "pass", "tolerance", "unit",
...}``. The expected values come from the physics, never from an earlier run:

- ``restitution_<pair>_noclip`` and ``contact_time_dd_noclip``: the analytic linear
  spring–dashpot, ``ζ = γ_n/(2 sqrt(k_n m_eff))``, ``e_n = exp(−πζ/sqrt(1−ζ²))``,
  ``t_c = π/sqrt(k_n/m_eff (1−ζ²))`` (docs/physics.md, contact law).
- ``restitution_<pair>_clip``: a fine integration of the 1-D contact ODE
  ``m_eff δ̈ = −max(k_n δ + γ_n δ̇, 0)`` (:func:`contact_ode`): with clipping the force reaches
  zero while δ > 0 and the grains then separate freely, so ``e_n`` is higher.
- ``slide_plate_accel``, ``slide_cylinder_accel``: a grain sliding on a wall that moves
  under it feels exactly ``μ F_n = μ m g`` along the slip, so it accelerates at ``μ g``
  along the wall velocity ``Ω ẑ × r`` (docs/physics.md, walls).
- ``energy_drift``: a frictionless, undamped packing conserves ``K + U_elastic``.

Pairs: ``dd`` two ``d`` grains, ``ds`` a ``d`` and a ``0.8 d`` grain, ``ss`` two ``0.8 d``
grains, ``dwall`` / ``swall`` a ``d`` / ``0.8 d`` grain against the end plate ``z = 0`` at rest
(a wall has infinite mass: ``m_eff = m``).
"""
from __future__ import annotations

import functools
import math
import time

import numpy as np

from . import _drumdem
from .config import RunConfig
from .physics import D, G, SMALL_RATIO, contact_time, damping_ratio, pair_masses, restitution, sphere_mass

__all__ = ["D", "G", "PAIRS", "contact_ode", "analytic_restitution", "analytic_contact_time",
           "pair_mass", "collide", "check_restitution", "check_contact_time", "slide",
           "check_slide_plate", "check_slide_cylinder", "dense_packing", "energy_run",
           "check_energy_drift", "CHECKS", "run_all"]

SMALL = SMALL_RATIO  # small-grain diameter / d (docs/physics.md, grains); D, G: drumdem.physics
PAIRS = ("dd", "ds", "ss", "dwall", "swall")

TOL_RESTITUTION = 5e-3   # relative
TOL_CONTACT_TIME = 1e-2  # relative
TOL_SLIDE = 1e-2         # relative
TOL_ENERGY = 1e-5        # relative secular drift


# ------------------------------------------------------------------------------------
# References from the physics

def grain_mass(diameter, density=None):
    """Mass of a sphere of that diameter [kg] (default density: the SimParams default)."""
    rho = _drumdem.SimParams().density if density is None else density
    return sphere_mass(rho, diameter)


def pair_mass(pair, density=None):
    """Effective mass m_eff of a contact kind [kg]: m_i m_j/(m_i + m_j), or m_i on a wall."""
    return pair_masses(grain_mass(D, density), grain_mass(SMALL * D, density))[pair]


_zeta = damping_ratio


def analytic_restitution(kn, gamma_n, m_eff):
    """e_n = exp(−πζ/sqrt(1−ζ²)) of the unclipped linear spring–dashpot (docs/physics.md, contact law)."""
    return restitution(damping_ratio(kn, gamma_n, m_eff))


def analytic_contact_time(kn, gamma_n, m_eff):
    """t_c = π/sqrt(k_n/m_eff (1−ζ²)) [s] (docs/physics.md, time integration)."""
    return contact_time(kn, m_eff, damping_ratio(kn, gamma_n, m_eff))


def contact_ode(kn, gamma_n, m_eff, clip, v0=1.0):
    """Integrate the head-on contact ``m_eff δ̈ = −F``, ``F = k_n δ + γ_n δ̇`` (``max(F, 0)``
    when ``clip``), from ``δ = 0, δ̇ = v0`` until δ returns to 0 (the grains separate).

    With clipping the force reaches zero at some δ > 0; the integration stops exactly there
    (an event, so the kink of max() is never stepped over) and the rest of the contact is
    free flight at constant δ̇. Returns ``(e_n, t_c)`` with ``e_n = −δ̇_end/v0``."""
    from scipy.integrate import solve_ivp

    def force(y):
        return kn * y[0] + gamma_n * y[1]

    def rhs(t, y):
        f = force(y)
        if clip and f < 0.0:
            f = 0.0
        return [y[1], -f / m_eff]

    def separated(t, y):
        return y[0]
    separated.terminal, separated.direction = True, -1

    def released(t, y):
        return force(y)
    released.terminal, released.direction = True, -1

    t_end = 20.0 * math.pi * math.sqrt(m_eff / kn)
    # δ leaves 0 upwards at t = 0, so the downward crossings below are the ends we want.
    sol = solve_ivp(rhs, (0.0, t_end), [0.0, v0], method="DOP853", rtol=1e-12, atol=1e-18 * v0,
                    events=[released] if clip else [separated], dense_output=False)
    if not sol.t_events[0].size:
        raise RuntimeError("contact ODE: the contact did not end")
    t1 = float(sol.t_events[0][0])
    delta, vel = (float(v) for v in sol.y_events[0][0])
    if clip:  # free flight from the release point back to δ = 0
        return -vel / v0, t1 + delta / -vel
    return -vel / v0, t1


# ------------------------------------------------------------------------------------
# Engine set-ups

def _params(threads=1):
    p = _drumdem.SimParams()
    p.threads = int(threads)
    return p


def _set_contacts(p, which, **values):
    """Assign ContactParams fields on all three entries of ``p.grain`` or ``p.wall``
    (the properties return copies: modify, then assign back)."""
    cs = getattr(p, which)
    for c in cs:
        for k, v in values.items():
            setattr(c, k, v)
    setattr(p, which, cs)


def _set_one_wall(p, w, **values):
    ws = p.wall
    for k, v in values.items():
        setattr(ws[w], k, v)
    p.wall = ws


def _pair_geometry(pair):
    """(radius_i, kind_i, radius_j, kind_j) with j = None for a wall."""
    r_d, r_s = D / 2, SMALL * D / 2
    return {"dd": (r_d, 0, r_d, 0), "ds": (r_d, 0, r_s, 1), "ss": (r_s, 1, r_s, 1),
            "dwall": (r_d, 0, None, None), "swall": (r_s, 1, None, None)}[pair]


def _contact_constants(p, pair):
    return p.wall[1] if pair.endswith("wall") else p.grain[{"dd": 0, "ds": 1, "ss": 2}[pair]]


def collide(pair, clip, steps_per_contact=1000, v0=0.1, refine=100, threads=1, params=None):
    """One head-on collision in the engine, no gravity, paper constants.

    Grains: ``i`` on the x axis moving +x, ``j`` beside it at +x moving −x, approach speed
    ``v0``, total momentum zero, no walls. Wall: the grain falls on the end plate ``z = 0`` at rest (cylinder
    off). ``dt = t_c/steps_per_contact`` (t_c of that pair). The step in which the overlap
    ends is redone with ``dt/refine``, so the end of the contact (where, without clipping,
    the force jumps from −γ_n δ̇ to 0) is resolved to ``dt/refine``. Entry and exit times
    are interpolated linearly in the gap between steps.

    Returns a dict: ``restitution`` (ratio of the normal relative speeds after/before),
    ``contact_time`` [s] (the time with overlap > 0), ``dt``, ``steps``, ``max_overlap`` [m].

    ``params``: the SimParams to start from instead of the defaults (``_params(threads)``),
    e.g. another tangential law (drumdem.backends.yade_checks); it is modified in place.
    """
    ri, ki, rj, kj = _pair_geometry(pair)
    wall = rj is None
    p = _params(threads) if params is None else params
    p.gravity = [0.0, 0.0, 0.0]
    p.clip = bool(clip)
    p.cylinder = False
    p.omega = 0.0
    p.radius, p.length = 0.5, 0.5
    if wall:
        p.plates, p.periodic = True, False
    else:
        p.plates, p.periodic = False, False
    cp = _contact_constants(p, pair)
    m_eff = pair_mass(pair, p.density)
    t_c = analytic_contact_time(cp.kn, cp.gamma_n, m_eff)
    dt = t_c / steps_per_contact
    p.dt = dt
    sim = _drumdem.Simulation(p)
    gap0 = 2.5 * v0 * dt  # the contact starts in the third step
    if wall:
        sim.add_particles(np.array([[0.0, 0.0, ri + gap0]]), np.array([ri]),
                          np.array([ki], np.uint8), np.array([[0.0, 0.0, -v0]]))

        def gap_and_vn():
            z = sim.positions()[0, 2]
            return z - ri, sim.velocities()[0, 2]  # separation rate of grain and plate
    else:
        sim.add_particles(np.array([[0.0, 0.0, 0.1], [ri + rj + gap0, 0.0, 0.1]]),
                          np.array([ri, rj]), np.array([ki, kj], np.uint8),
                          np.array([[v0 / 2, 0.0, 0.0], [-v0 / 2, 0.0, 0.0]]))

        def gap_and_vn():
            x, v = sim.positions(), sim.velocities()
            sep = x[1] - x[0]
            dist = float(np.linalg.norm(sep))
            return dist - (ri + rj), float(np.dot(v[1] - v[0], sep / dist))

    t_prev, g_prev = sim.time, gap_and_vn()[0]
    t_in = None
    max_overlap = 0.0
    fine = False
    limit = 20 * steps_per_contact
    for _ in range(limit):
        state = sim.save_state()
        sim.step(1)
        g, vn = gap_and_vn()
        if t_in is None and g < 0.0:
            t_in = t_prev + (sim.time - t_prev) * g_prev / (g_prev - g)
        if g < 0.0:
            max_overlap = max(max_overlap, -g)
        if t_in is not None and g >= 0.0:
            if not fine and refine > 1:
                # redo the step that ended the contact with a fine dt
                sim.load_state(state)
                q = sim.params
                q.dt = dt / refine
                sim.params = q
                fine = True
                continue
            t_out = t_prev + (sim.time - t_prev) * g_prev / (g_prev - g)
            return {"restitution": vn / v0, "contact_time": t_out - t_in, "dt": dt,
                    "steps": sim.steps, "max_overlap": max_overlap, "t_c_analytic": t_c}
        t_prev, g_prev = sim.time, g
    raise RuntimeError(f"collision {pair}: the contact did not end in {limit} steps")


def _record(name, measured, expected, tol, unit="", **extra):
    rel = abs(measured - expected) / abs(expected)
    rec = {"name": name, "measured": float(measured), "expected": float(expected),
           "pass": bool(rel <= tol), "tolerance": tol, "unit": unit,
           "relative_error": float(rel)}
    rec.update(extra)
    return rec


def check_restitution(pair, clip, threads=1, **kw):
    """``restitution_<pair>_<clip|noclip>``: measured e_n vs the analytic (noclip) or the fine
    ODE (clip) value, within 0.5 %."""
    p = _params()
    cp = _contact_constants(p, pair)
    m_eff = pair_mass(pair, p.density)
    if clip:
        expected = contact_ode(cp.kn, cp.gamma_n, m_eff, clip=True)[0]
        ref = "ODE m_eff δ̈ = −max(k_n δ + γ_n δ̇, 0), DOP853 rtol 1e-12"
    else:
        expected = analytic_restitution(cp.kn, cp.gamma_n, m_eff)
        ref = "exp(−πζ/sqrt(1−ζ²))"
    res = collide(pair, clip, threads=threads, **kw)
    return _record(f"restitution_{pair}_{'clip' if clip else 'noclip'}", res["restitution"],
                   expected, TOL_RESTITUTION, "", m_eff=m_eff,
                   zeta=_zeta(cp.kn, cp.gamma_n, m_eff), dt=res["dt"], reference=ref)


def check_contact_time(threads=1, **kw):
    """``contact_time_dd_noclip`` [s]: duration of overlap of a dd collision without
    clipping vs t_c = π/sqrt(k_n/m_eff (1−ζ²)), within 1 %."""
    p = _params()
    cp = p.grain[0]
    m_eff = pair_mass("dd", p.density)
    res = collide("dd", False, threads=threads, **kw)
    return _record("contact_time_dd_noclip", res["contact_time"],
                   analytic_contact_time(cp.kn, cp.gamma_n, m_eff), TOL_CONTACT_TIME, "s",
                   dt=res["dt"])


# ------------------------------------------------------------------------------------
# Sliding on a moving wall

def wall_contact(x, wall, rho_c):
    """Contact point and the normal from the grain into the wall, for a grain centred at
    ``x`` on the plate z = 0 (``wall`` "plate") or on the cylinder of radius ``rho_c``."""
    if wall == "plate":
        return np.array([x[0], x[1], 0.0]), np.array([0.0, 0.0, -1.0])
    rho = math.hypot(x[0], x[1])
    nrm = np.array([x[0] / rho, x[1] / rho, 0.0])
    return rho_c * nrm + np.array([0.0, 0.0, x[2]]), nrm


def slide(wall, omega=None, wall_speed=0.5, mu=None, window=(0.002, 0.012), dt=2e-6,
          threads=1, sample_every=10, params=None):
    """A ``d`` grain with rotations blocked starts at rest, at the equilibrium overlap
    ``δ = m g/k_n``, on a wall moving under it, and slides.

    ``wall="plate"``: on the end plate z = 0, gravity (0, 0, −g) into the plate, cylinder
    off, at ρ0 = 5 cm from the axis. ``wall="cylinder"``: at the bottom of the cylinder
    (R = 0.5 m, no plates), the usual gravity −y. Ω is chosen so the wall speed at the grain
    is ``wall_speed`` (sign kept if ``omega`` is given). ``mu`` sets that wall's μ.

    Over ``window`` [s] the velocity, projected on the unit wall velocity ê = sign(Ω) ẑ × r̂
    at the grain's current position, is fitted by a straight line; its slope is the
    measured acceleration (μ g expected while it slides: the slip speed stays far above
    μ m g/γ_t, where the regularized law would turn viscous). The window is kept short so
    the grain stays where it started (on the cylinder it barely climbs: g sin θ ≪ μ g).

    Returns a dict: ``accel`` [m/s²], ``expected`` (μ g), ``accel_vector`` (mean
    acceleration over the window, [m/s²]), ``slip_min`` [m/s], ``slip_viscous`` (μ m g/γ_t),
    ``omega``, ``max_tangential_speed`` [m/s], ``direction`` (ê at the start),
    ``velocity_end``, ``position_end``, ``overlap`` (the initial δ = m g/k_n [m]).
    ``params``: the SimParams to start from instead of the defaults, as in :func:`collide`."""
    p = _params(threads) if params is None else params
    p.block_rotations = True
    p.dt = dt
    r = D / 2
    m = grain_mass(D, p.density)
    if wall == "plate":
        w, rho_c = 1, 0.05                    # plate z = 0; grain 5 cm off the axis
        p.cylinder, p.plates, p.periodic = False, True, False
        p.radius, p.length = 0.2, 0.1
        p.gravity = [0.0, 0.0, -G]
    elif wall == "cylinder":
        w, rho_c = 0, 0.5                     # the cylinder, R = 0.5 m
        p.cylinder, p.plates, p.periodic = True, False, False
        p.radius, p.length = rho_c, 0.05
        p.gravity = [0.0, -G, 0.0]
    else:
        raise ValueError(f"wall must be 'plate' or 'cylinder', not {wall!r}")
    if mu is not None:
        _set_one_wall(p, w, mu=mu)
    cp = p.wall[w]
    delta = m * G / cp.kn                     # equilibrium overlap
    if wall == "plate":
        pos = np.array([[rho_c, 0.0, r - delta]])
    else:
        pos = np.array([[0.0, -(rho_c - r + delta), 0.02]])
    if omega is None:
        omega = wall_speed / rho_c
    p.omega = float(omega)
    sim = _drumdem.Simulation(p)
    sim.add_particles(pos, np.array([r]), np.array([0], np.uint8))
    sgn = 1.0 if omega >= 0 else -1.0

    def unit_wall_velocity(c):
        e = sgn * np.array([-c[1], c[0], 0.0])
        return e / np.linalg.norm(e)

    e0 = unit_wall_velocity(wall_contact(pos[0], wall, rho_c)[0])
    n0 = int(round(window[0] / dt))
    n1 = int(round(window[1] / dt))
    sim.step(n0)
    ts, vp, vs, slips = [], [], [], []
    for k in range(n0, n1 + 1, sample_every):
        x = sim.positions()[0]
        v = sim.velocities()[0]
        c, nrm = wall_contact(x, wall, rho_c)
        ts.append(sim.time)
        vp.append(float(np.dot(v, unit_wall_velocity(c))))
        vs.append(v.copy())
        slip = omega * np.array([-c[1], c[0], 0.0]) - v   # wall point Ω ẑ × c minus grain
        slips.append(float(np.linalg.norm(slip - np.dot(slip, nrm) * nrm)))
        if k + sample_every <= n1:
            sim.step(sample_every)
    ts, vp = np.array(ts), np.array(vp)
    slope = float(np.polyfit(ts - ts.mean(), vp, 1)[0])
    acc_vec = (vs[-1] - vs[0]) / (ts[-1] - ts[0])
    viscous = cp.mu * m * G / cp.gamma_t if cp.gamma_t > 0 else math.inf
    return {"accel": slope, "expected": cp.mu * G, "accel_vector": acc_vec.tolist(),
            "slip_min": min(slips), "slip_viscous": viscous, "omega": omega,
            "direction": e0.tolist(), "max_tangential_speed": float(np.max(np.abs(vp))),
            "mu": cp.mu, "velocity_end": vs[-1].tolist(),
            "position_end": sim.positions()[0].tolist(), "overlap": delta}


def _check_slide(name, wall, threads=1):
    res = slide(wall, threads=threads)
    rec = _record(name, res["accel"], res["expected"], TOL_SLIDE, "m/s²", omega=res["omega"],
                  slip_min=res["slip_min"], slip_viscous=res["slip_viscous"])
    # sliding means the slip speed stayed far above the viscous threshold μ m g/γ_t
    if not res["slip_min"] > 10 * res["slip_viscous"]:
        rec["pass"] = False
    return rec


def check_slide_plate(threads=1):
    """``slide_plate_accel`` [m/s²]: μ g within 1 %."""
    return _check_slide("slide_plate_accel", "plate", threads)


def check_slide_cylinder(threads=1):
    """``slide_cylinder_accel`` [m/s²]: μ g within 1 %."""
    return _check_slide("slide_cylinder_accel", "cylinder", threads)


# ------------------------------------------------------------------------------------
# Energy conservation of a dense, frictionless, undamped packing

def _default_dt(p):
    """docs/physics.md, time integration: dt = t_c,min/50, t_c,min of the small–small pair (m_eff = m_small/2)."""
    cp = p.grain[2]
    return analytic_contact_time(cp.kn, cp.gamma_n, pair_mass("ss", p.density)) / 50.0


@functools.lru_cache(maxsize=4)
def dense_packing(seed=1, target_overlap=1.2e-5, n_max=1000):
    """A jammed bidisperse packing in a small closed drum (about 380 grains, R ≈ 5 d,
    L = 0.8 R), made once per process and cached.

    Grains are inserted at random (no gravity, frictionless, default normal damping) in a
    drum of R = 6.25 d, L = 5 d, which is then shrunk until the packing is jammed and, at
    rest, its RMS overlap reaches ``target_overlap`` [m]. A merely gravity-settled bed does
    not stay dense once gravity is switched off and the grains are given random speeds of
    order 0.05 m/s: its overlaps (≈ m g/k_n ≈ 4e-8 m per layer) are far below the
    v sqrt(m/k_n) ≈ 3e-6 m that such a speed opens, and it boils into a gas. The RMS overlap
    here keeps most contacts closed.

    Returns ``(radius, length, positions, radii, kinds)``."""
    p = _params()
    p.radius, p.length = 6.25 * D, 5.0 * D
    p.gravity = [0.0, 0.0, 0.0]
    p.dt = _default_dt(p)
    _set_contacts(p, "grain", mu=0.0, gamma_t=0.0)
    _set_contacts(p, "wall", mu=0.0, gamma_t=0.0)
    sim = _drumdem.Simulation(p)
    idx = np.arange(n_max)
    radii = np.where(idx % 2 == 0, D / 2, SMALL * D / 2)
    kinds = (idx % 2).astype(np.uint8)
    n = sim.insert_random(radii, kinds, seed, 2000, 0.0)
    aspect = p.length / p.radius
    kn = p.grain[0].kn

    def rms_overlap(dg):
        return math.sqrt(2.0 * dg["elastic_energy"] / (kn * max(dg["contacts"], 1)))

    def shrink(dr, steps):
        q = sim.params
        q.radius -= dr
        q.length = aspect * q.radius
        sim.params = q
        sim.step(steps)

    # 1. fast: the walls move in at 0.05 m/s until the grains touch everywhere
    for _ in range(20000):
        shrink(0.05 * 200 * p.dt, 200)
        dg = sim.diagnostics()
        if dg["contacts"] > 2 * n:
            break

    def relaxed(dg, ratio):
        return dg["kinetic_energy"] < ratio * dg["elastic_energy"]

    # 2. slow: small shrinks, each followed by a short relaxation, until the packing is
    #    jammed (nearly at rest) with the target overlap
    for _ in range(2000):
        for _ in range(5):
            sim.step(1000)
            dg = sim.diagnostics()
            if relaxed(dg, 1e-3):
                break
        rms = rms_overlap(dg)
        if rms >= target_overlap and relaxed(dg, 1e-3):
            break
        shrink((1e-3 if rms < 0.25 * target_overlap else 2e-4) * sim.params.radius, 200)
    # 3. let it come to rest
    for _ in range(20):
        sim.step(1000)
        if relaxed(sim.diagnostics(), 1e-5):
            break
    q = sim.params
    return (q.radius, q.length, sim.positions(), sim.radii(), sim.kinds())


def energy_run(steps=100_000, speed=0.05, seed=3, threads=1, warmup=10_000, packing_seed=1,
               dt_fraction=50):
    """Total energy E = K_trans + K_rot + U_elastic of the dense packing, frictionless
    (μ = 0, γ_t = 0) and undamped (γ_n = 0), no gravity, walls at rest, random velocities
    of RMS speed ``speed`` [m/s], at the default dt = t_c,min/50.

    Velocity Verlet does not conserve E exactly: E fluctuates at O((ω dt)²) about a
    "shadow" energy that it does conserve (with smooth forces), and every contact opening or
    closing inside a step (the force has a kink at δ = 0) adds a small random error. After
    ``warmup`` steps (so the fluctuation has reached its steady level), the secular drift is
    measured as |mean E over the last 1 % of steps − mean E over the first 1 %| / E0, which
    averages the fast fluctuation out; the peak-to-peak fluctuation is reported too.

    Returns a dict: ``drift``, ``drift_over_kinetic`` (the same change over the initial
    kinetic energy), ``peak_to_peak``, ``E0``, ``kinetic_fraction``, ``contacts_kept``
    (fraction of the initial contacts still closed at the end), ``n``, ``steps``, ``dt``,
    ``seconds``."""
    t0 = time.perf_counter()
    radius, length, pos, radii, kinds = dense_packing(packing_seed)
    p = _params(threads)
    p.radius, p.length = radius, length
    p.gravity = [0.0, 0.0, 0.0]
    p.dt = _default_dt(p) * 50.0 / dt_fraction
    _set_contacts(p, "grain", mu=0.0, gamma_t=0.0, gamma_n=0.0)
    _set_contacts(p, "wall", mu=0.0, gamma_t=0.0, gamma_n=0.0)
    rng = np.random.default_rng(seed)
    vel = rng.normal(0.0, speed / math.sqrt(3.0), (len(radii), 3))
    sim = _drumdem.Simulation(p)
    sim.add_particles(pos, radii, kinds, vel)
    sim.step(warmup)

    def energy():
        dg = sim.diagnostics()
        return dg["kinetic_energy"] + dg["elastic_energy"], dg

    E0, dg0 = energy()
    K0 = dg0["kinetic_energy"]
    pairs0 = {tuple(r) for r in sim.contact_pairs()}
    window = max(1, steps // 100)
    coarse = 100
    first = []
    for _ in range(window):
        sim.step(1)
        first.append(energy()[0])
    middle = []
    remaining = steps - 2 * window
    while remaining > 0:
        k = min(coarse, remaining)
        sim.step(k)
        remaining -= k
        middle.append(energy()[0])
    last = []
    for _ in range(window):
        sim.step(1)
        last.append(energy()[0])
    pairs1 = {tuple(r) for r in sim.contact_pairs()}
    allE = np.array([E0] + first + middle + last)
    change = float(np.mean(last) - np.mean(first))
    return {"drift": abs(change) / E0, "drift_over_kinetic": abs(change) / K0,
            "peak_to_peak": float(allE.max() - allE.min()) / E0, "E0": E0,
            "kinetic_fraction": K0 / E0,
            "contacts_kept": len(pairs0 & pairs1) / max(len(pairs0), 1),
            "n": len(sim), "steps": steps, "dt": p.dt, "seconds": time.perf_counter() - t0,
            "final": sim.diagnostics()}


def check_energy_drift(steps=100_000, threads=1):
    """``energy_drift``: relative secular drift of K + U_elastic below 1e-5 (see
    :func:`energy_run`)."""
    res = energy_run(steps=steps, threads=threads)
    rec = {"name": "energy_drift", "measured": res["drift"], "expected": 0.0,
           "pass": bool(res["drift"] < TOL_ENERGY), "tolerance": TOL_ENERGY, "unit": "",
           "peak_to_peak": res["peak_to_peak"], "drift_over_kinetic": res["drift_over_kinetic"],
           "kinetic_fraction": res["kinetic_fraction"], "contacts_kept": res["contacts_kept"],
           "n": res["n"], "steps": res["steps"], "dt": res["dt"]}
    return rec


# ------------------------------------------------------------------------------------
# Sticking contacts: the viscous tangential branch under a steady load (docs/physics.md, tangential stability)
#
# Below the Coulomb cap the paper's law is F_t = −γ_t v_t. A contact loaded tangentially
# below μF_n must then sit at the fixed point v_t = F_t/γ_t (a slow creep), with a smooth
# force of one sign. Integrated explicitly, one step multiplies the slip by
# (1 − (7/2) γ_t dt/m_eff): above 1 the force flips sign every step, above 2 it grows until
# it hits ±μF_n. Each check runs the paper's constants at a stiffness s with its automatic
# dt (RunConfig: t_c,min/50, the slip cap of time.tangential_bound = "cap") and, for
# contrast, the same set-up with the cap off.

STICK_TILT = math.radians(10.0)   # below the friction angle atan(0.3) = 16.7°
STICK_STIFFNESS = (1.0, 0.01)
TOL_STICK = 1e-2                  # relative, steady tangential force vs its analytic value
STICK_RECORD_STEPS = 2000


def _stick_params(stiffness, threads=1, slip_cap=True):
    cfg = RunConfig({"time": {"stiffness": float(stiffness)}})
    p = cfg.sim_params(threads=threads)
    p.slip_cap = bool(slip_cap)
    return cfg, p


def _sign_flips(series):
    """Step-to-step sign changes of a scalar series (zeros skipped)."""
    s = np.sign(np.asarray(series, float))
    s = s[s != 0]
    return int(np.count_nonzero(s[1:] != s[:-1]))


def stick_rolling(stiffness, threads=1, slip_cap=True, settle=0.05, steps=STICK_RECORD_STEPS):
    """A small grain on the end plate z = 0 with gravity tilted by STICK_TILT (rotations
    free). It rolls without slipping: the contact sticks and carries the steady friction
    F_t = (2/7) m g sin θ up the slope (I = 2/5 m r²), far below μ m g cos θ; the slip
    creeps at F_t/γ_t. Returns the mean and extremes of the tangential force over ``steps``
    steps after ``settle`` seconds, its sign flips and the slip speed."""
    cfg, p = _stick_params(stiffness, threads, slip_cap)
    p.cylinder, p.plates, p.periodic = False, True, False
    p.radius, p.length = 0.2, 0.1
    g = np.array([G * math.sin(STICK_TILT), 0.0, -G * math.cos(STICK_TILT)])
    p.gravity = g.tolist()
    sim = _drumdem.Simulation(p)
    r = SMALL * D / 2
    m = grain_mass(SMALL * D, p.density)
    delta = m * G * math.cos(STICK_TILT) / p.wall[1].kn
    sim.add_particles(np.array([[0.0, 0.0, r - delta]]), np.array([r]), np.array([1], np.uint8))
    sim.advance(settle)
    ft, slip = [], []
    for _ in range(steps):
        sim.step(1)
        f = sim.forces()[0] - m * g            # the wall's force on the grain
        ft.append(f[0])
        v, w = sim.velocities()[0], sim.angular_velocities()[0]
        vc = v + np.cross(w, np.array([0.0, 0.0, -r]))
        slip.append(math.hypot(vc[0], vc[1]))
    ft = np.array(ft)
    return {"force_mean": float(ft.mean()), "force_min": float(ft.min()), "force_max": float(ft.max()),
            "expected": -2.0 / 7.0 * m * G * math.sin(STICK_TILT), "flips": _sign_flips(ft),
            "slip_max": float(max(slip)), "slip_mean": float(np.mean(slip)),
            "coulomb": p.wall[1].mu * m * G * math.cos(STICK_TILT),
            "gamma_t_used": sim.effective_gamma_t()["s_plate_bottom"], "dt": p.dt}


def stick_pinned(stiffness, threads=1, slip_cap=True, settle=0.05, steps=STICK_RECORD_STEPS):
    """A small grain squeezed between the two end plates (L = 2r − 2δ0, μ k_n δ0 = 1.5 m g,
    no cylinder), gravity along −y in the plates' plane: each plate carries F_t = m g/2
    upwards, a third of its Coulomb cap, on a grain with two contacts (its rotation mode
    couples both). Returns the two contacts' steady tangential forces, flips and slip."""
    cfg, p = _stick_params(stiffness, threads, slip_cap)
    m = grain_mass(SMALL * D, p.density)
    r = SMALL * D / 2
    delta0 = 1.5 * m * G / (p.wall[1].mu * p.wall[1].kn)
    p.cylinder, p.plates, p.periodic = False, True, False
    p.radius, p.length = 0.2, 2 * r - 2 * delta0
    p.gravity = [0.0, -G, 0.0]
    sim = _drumdem.Simulation(p)
    sim.add_particles(np.array([[0.0, 0.0, 0.5 * p.length]]), np.array([r]), np.array([1], np.uint8))
    sim.advance(settle)
    f2, f3, slip = [], [], []
    for _ in range(steps):
        sim.step(1)
        c = sim.contacts()
        by_wall = {int(row[1]): row for row in c}
        f2.append(by_wall[-2][4])
        f3.append(by_wall[-3][4])
        slip.append(max(float(np.linalg.norm(by_wall[w][6:9])) for w in (-2, -3)))
    f2, f3 = np.array(f2), np.array(f3)
    return {"force_mean": float(0.5 * (f2.mean() + f3.mean())), "force_min": float(min(f2.min(), f3.min())),
            "force_max": float(max(f2.max(), f3.max())), "expected": 0.5 * m * G,
            "flips": _sign_flips(f2) + _sign_flips(f3), "slip_max": float(max(slip)),
            "coulomb": p.wall[1].mu * p.wall[1].kn * delta0,
            "gamma_t_used": sim.effective_gamma_t()["s_plate_bottom"], "dt": p.dt}


def stick_heap(stiffness, threads=1, slip_cap=True, n=600, settle_ke=1e-6, steps=200, seed=5):
    """A small heap at rest: up to ``n`` grains inserted in a drum of R = 6 d, L = 4 d at
    rest (Ω = 0) and settled, then ``steps`` steps of contact forces. Over the contacts
    present on consecutive steps: the fraction whose tangential force reverses from one step
    to the next (F_t · F_t,prev < 0), the fraction on the Coulomb cap (sliding), and the
    kinetic energy per grain in m g d. A heap at rest has neither flips nor many contacts at
    the cap; an unstable viscous branch sends its contacts to ±μF_n."""
    cfg, p = _stick_params(stiffness, threads, slip_cap)
    p.radius, p.length = 6 * D, 4 * D
    sim = _drumdem.Simulation(p)
    kinds = (np.arange(n) % 2).astype(np.uint8)
    radii = np.where(kinds == 0, D / 2, SMALL * D / 2)
    got = sim.insert_random(radii, kinds, seed, 2000, 1e-3 * D)
    unit = grain_mass(D, p.density) * G * D
    for _ in range(400):          # settle: at most 4 s
        sim.advance(0.01)
        if sim.diagnostics()["kinetic_energy"] / got < settle_ke * unit:
            break
    sim.advance(0.05)
    prev, flips, sliding, pairs, ke = None, 0, 0, 0, []
    for _ in range(steps):
        sim.step(1)
        now = {(int(row[0]), int(row[1])): (row[3:6], row[9]) for row in sim.contacts()}
        if prev is not None:
            for key, (ft, sl) in now.items():
                if key not in prev:
                    continue
                pairs += 1
                sliding += int(sl)
                flips += int(float(np.dot(ft, prev[key][0])) < 0.0)
        prev = now
        ke.append(sim.diagnostics()["kinetic_energy"] / got / unit)
    return {"flip_fraction": flips / max(pairs, 1), "sliding_fraction": sliding / max(pairs, 1),
            "contact_steps": pairs, "ke_per_grain": float(np.mean(ke)), "n": got, "dt": p.dt}


def _stick_check(name, res, stiffness, uncapped):
    rec = _record(name, res["force_mean"], res["expected"], TOL_STICK, "N", stiffness=stiffness,
                  dt=res["dt"], flips=res["flips"], force_min=res["force_min"],
                  force_max=res["force_max"], slip_max=res["slip_max"], coulomb=res["coulomb"],
                  gamma_t_used=res["gamma_t_used"], flips_without_cap=uncapped["flips"],
                  force_range_without_cap=[uncapped["force_min"], uncapped["force_max"]])
    rec["pass"] = bool(rec["pass"] and res["flips"] == 0 and np.sign(res["force_min"]) == np.sign(res["force_max"]))
    return rec


def check_stick_rolling(stiffness, threads=1):
    """``stick_rolling_plate_s<s>`` [N]: the steady friction of a grain rolling on a tilted
    plate, (2/7) m g sin θ within 1 %, single-signed, no step-to-step sign flip."""
    return _stick_check(f"stick_rolling_plate_s{stiffness:g}", stick_rolling(stiffness, threads),
                        stiffness, stick_rolling(stiffness, threads, slip_cap=False))


def check_stick_pinned(stiffness, threads=1):
    """``stick_pinned_plates_s<s>`` [N]: a grain pinned between the plates holds m g/2 on
    each, within 1 %, single-signed, no sign flip."""
    return _stick_check(f"stick_pinned_plates_s{stiffness:g}", stick_pinned(stiffness, threads),
                        stiffness, stick_pinned(stiffness, threads, slip_cap=False))


TOL_HEAP_FLIPS = 0.01
# At s = 1 a settled heap holds 17 % of its contacts at the cap (grains barely touching creep
# past μF_n/γ_t); an unstable viscous branch puts 57 % (s = 0.1) to 83 % (s = 0.01) there.
MAX_HEAP_SLIDING = 0.30


def check_stick_heap(stiffness, threads=1):
    """``stick_heap_s<s>``: fraction of a resting heap's contacts whose tangential force
    reverses between consecutive steps, at most 1 %, and at most 30 % of them at the cap."""
    res = stick_heap(stiffness, threads)
    unc = stick_heap(stiffness, threads, slip_cap=False)
    return {"name": f"stick_heap_s{stiffness:g}", "measured": res["flip_fraction"], "expected": 0.0,
            "pass": bool(res["flip_fraction"] <= TOL_HEAP_FLIPS and res["sliding_fraction"] <= MAX_HEAP_SLIDING),
            "tolerance": TOL_HEAP_FLIPS, "max_sliding_fraction": MAX_HEAP_SLIDING,
            "unit": "", "stiffness": stiffness, "dt": res["dt"], "n": res["n"],
            "contact_steps": res["contact_steps"], "sliding_fraction": res["sliding_fraction"],
            "ke_per_grain_mgd": res["ke_per_grain"],
            "flip_fraction_without_cap": unc["flip_fraction"],
            "sliding_fraction_without_cap": unc["sliding_fraction"],
            "ke_per_grain_mgd_without_cap": unc["ke_per_grain"]}


# ------------------------------------------------------------------------------------

def _checks():
    out = []
    for pair in PAIRS:
        for clip in (True, False):
            out.append((f"restitution_{pair}_{'clip' if clip else 'noclip'}",
                        functools.partial(check_restitution, pair, clip)))
    out.append(("contact_time_dd_noclip", check_contact_time))
    out.append(("slide_plate_accel", check_slide_plate))
    out.append(("slide_cylinder_accel", check_slide_cylinder))
    out.append(("energy_drift", check_energy_drift))
    for stiff in STICK_STIFFNESS:
        out.append((f"stick_rolling_plate_s{stiff:g}", functools.partial(check_stick_rolling, stiff)))
        out.append((f"stick_pinned_plates_s{stiff:g}", functools.partial(check_stick_pinned, stiff)))
        out.append((f"stick_heap_s{stiff:g}", functools.partial(check_stick_heap, stiff)))
    return out


CHECKS = _checks()


def run_all(threads=1, progress=None):
    """Run every check (docs/commands.md, validate) and return the list of records. ``progress(name)`` is
    called before each check, if given. A check that raises is recorded as failed, with
    its ``error``."""
    records = []
    for name, fn in CHECKS:
        if progress is not None:
            progress(name)
        t0 = time.perf_counter()
        try:
            rec = fn(threads=threads)
        except Exception as err:  # a check that cannot run has failed; report, go on
            rec = {"name": name, "measured": math.nan, "expected": math.nan, "pass": False,
                   "tolerance": math.nan, "unit": "", "error": f"{type(err).__name__}: {err}"}
        rec["seconds"] = time.perf_counter() - t0
        records.append(rec)
    return records
