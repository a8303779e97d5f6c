"""YADE's own restitution and sliding measurements, the set-ups of :mod:`drumdem.validate`,
so the two engines can be compared number by number (docs/commands.md; README, the stock-YADE backend).

YADE side (stock ``Law2_ScGeom_ViscElPhys_Basic``, materials from
:func:`drumdem.backends.yade.material_values`, i.e. the contact constants of a default
``RunConfig``: paper constants, stiffness 1):

- :func:`yade_collide` ``(pair)``: a head-on collision without gravity. ``dd``, ``ds``, ``ss``:
  two spheres, approach speed ``v0``, total momentum zero; ``dwall`` / ``swall``: a ``d`` /
  ``0.8 d`` grain falling on a ``Wall`` plate ``z = 0`` at rest; ``dfacet`` / ``sfacet`` (extra):
  on a facet of the shell material. ``dt = t_c/steps_per_contact`` with ``t_c`` of that
  pair. YADE always clips the normal force at zero, so only the ``_clip`` checks exist.
  The restitution is the ratio of the normal relative speeds after/before; the contact
  time counts the steps with a real interaction and interpolates entry and exit linearly
  in the gap (as validate.collide does).
- :func:`yade_slide` ``(wall)``: a ``d`` grain with rotations blocked starts at rest, at the
  equilibrium overlap, on a spinning wall: ``plate`` (a ``Wall`` z = 0, 5 cm off the axis,
  gravity into the plate), ``cylinder`` (the bottom of a facet shell of R = 0.5 m, usual
  gravity, on the middle of a flat). Its velocity along the wall velocity ``Ω ẑ × r`` is
  fitted by a straight line over ``window``: the slope is ``μ g`` while it slides.

Native side with the spring–slider law (:func:`native_collide`, :func:`native_slide`): the
same set-ups as ``validate.collide`` / ``validate.slide`` with ``tangential`` selectable;
with the paper's law they reproduce validate's numbers bit for bit (tests check it).

:func:`compare` runs both and returns the records; ``results/yade/README.md`` lists them.
"""
from __future__ import annotations

import math

import numpy as np

from .. import _drumdem
from ..config import G, RunConfig
from .. import validate as V
from .yade import import_yade, material_values, shell_facets, shell_segments

__all__ = ["YADE_PAIRS", "yade_collide", "yade_slide", "native_collide", "native_slide",
           "check_pair", "check_slide", "compare"]

YADE_PAIRS = ("dd", "ds", "ss", "dwall", "swall", "dfacet", "sfacet")
TOL_AGREE_RESTITUTION = 2e-3   # relative, YADE vs native spring–slider
TOL_AGREE_SLIDE = 1e-2         # relative


def _default_config():
    return RunConfig({"contact": {"tangential": "spring_slider"}})


class _Scene:
    """One YADE scene for the checks, reset before each (switches back afterwards)."""

    _index = None

    def __enter__(self):
        yade = import_yade()
        O = yade.Omega()
        if _Scene._index is None:
            _Scene._index = O.addScene()
        self.prev = O.thisScene
        O.switchToScene(_Scene._index)
        O.resetThisScene()
        self.O, self.W = O, yade.wrapper
        return self

    def __exit__(self, *exc):
        self.O.resetThisScene()
        self.O.switchToScene(self.prev)
        return False


def _materials(sc, cfg, which):
    """ViscElMat ids for 'large', 'small', 'plates', 'cylinder' (friction angles from the
    config, one MatchMaker with algo='val')."""
    kn, cn, ks = (material_values(cfg, f) for f in ("kn", "gamma_n", "kt"))
    ids = {}
    for k in which:
        ids[k] = sc.O.materials.append(sc.W.ViscElMat(kn=kn[k], cn=cn[k], ks=ks[k], cs=0.0,
                                                      frictionAngle=0.5, density=cfg.density))
    pair_of = {("large", "large"): "dd", ("large", "small"): "ds", ("small", "small"): "ss"}
    matches = []
    keys = list(ids)
    for i, a in enumerate(keys):
        for b in keys[i:]:
            name = pair_of.get((a, b)) or pair_of.get((b, a))
            if name is None:
                wall = a if a in ("plates", "cylinder") else b
                name = wall if wall in ("plates", "cylinder") else "dd"
            matches.append((ids[a], ids[b], math.atan(cfg.contact(name)["mu"])))
    frict = sc.W.MatchMaker(matches=matches, algo="val", val=math.atan(cfg.contact("dd")["mu"]))
    return ids, frict


def _engines(sc, frict, gravity, extra=()):
    W = sc.W
    return ([W.ForceResetter(),
             W.InsertionSortCollider([W.Bo1_Sphere_Aabb(), W.Bo1_Facet_Aabb(), W.Bo1_Wall_Aabb()]),
             W.InteractionLoop([W.Ig2_Sphere_Sphere_ScGeom(), W.Ig2_Facet_Sphere_ScGeom(),
                                W.Ig2_Wall_Sphere_ScGeom()],
                               [W.Ip2_ViscElMat_ViscElMat_ViscElPhys(frictAngle=frict)],
                               [W.Law2_ScGeom_ViscElPhys_Basic()])]
            + list(extra)
            + [W.NewtonIntegrator(damping=0.0, gravity=gravity)])


def _run(O, n):
    """n steps (O.run(n, True) costs a ~40 ms poll per call; O.step() does not)."""
    for _ in range(int(n)):
        O.step()


def _pair_masses(cfg):
    m = cfg.pair_masses()
    m["dfacet"], m["sfacet"] = m["dwall"], m["swall"]
    return m


def _pair_constants(cfg, pair):
    if pair in ("dd", "ds", "ss"):
        return cfg.contact(pair)
    return cfg.contact("plates" if pair.endswith("wall") else "cylinder")


# ----------------------------------------------------------------------------------------
# YADE

def yade_collide(pair, steps_per_contact=1000, v0=0.1, chunk=25):
    """One head-on collision in stock YADE (see the module doc). Returns a dict like
    ``validate.collide``: ``restitution``, ``contact_time`` [s], ``dt``, ``steps``,
    ``max_overlap`` [m], ``t_c_analytic`` [s], plus the contact's ``kn, cn, ks`` and
    ``tan_phi`` as YADE made them."""
    import_yade()
    from yade import utils

    cfg = _default_config()
    D, Ds = cfg.diameters()
    ri, rj = {"dd": (D / 2, D / 2), "ds": (D / 2, Ds / 2), "ss": (Ds / 2, Ds / 2)}.get(pair, (None, None))
    wall = pair not in ("dd", "ds", "ss")
    if wall:
        ri = (D if pair[0] == "d" else Ds) / 2
    cp = _pair_constants(cfg, pair)
    m_eff = _pair_masses(cfg)[pair]
    t_c = V.analytic_contact_time(cp["kn"], cp["gamma_n"], m_eff)
    dt = t_c / steps_per_contact
    gap0 = 2.5 * v0 * dt
    with _Scene() as sc:
        O = sc.O
        which = ["large", "small"] + (["plates"] if pair.endswith("wall") else
                                      ["cylinder"] if pair.endswith("facet") else [])
        mats, frict = _materials(sc, cfg, which)
        kind_i = "large" if ri == D / 2 else "small"
        if not wall:
            kind_j = "large" if rj == D / 2 else "small"
            a = O.bodies.append(utils.sphere((0.0, 0.0, 0.1), ri, material=mats[kind_i]))
            b = O.bodies.append(utils.sphere((ri + rj + gap0, 0.0, 0.1), rj, material=mats[kind_j]))
            O.bodies[a].state.vel = (v0 / 2, 0.0, 0.0)
            O.bodies[b].state.vel = (-v0 / 2, 0.0, 0.0)

            def gap_and_vn():
                pa, pb = O.bodies[a].state.pos, O.bodies[b].state.pos
                vel_a, vel_b = O.bodies[a].state.vel, O.bodies[b].state.vel
                sep = np.array([pb[k] - pa[k] for k in range(3)])
                dist = float(np.linalg.norm(sep))
                dv = np.array([vel_b[k] - vel_a[k] for k in range(3)])
                return dist - (ri + rj), float(np.dot(dv, sep / dist))
        else:
            if pair.endswith("wall"):
                O.bodies.append(utils.wall((0, 0, 0), axis=2, sense=1, material=mats["plates"]))
            else:  # one flat of the shell material: the square 0.1 m × 0.1 m at z = 0
                h = 0.05
                O.bodies.append(utils.facet(((-h, -h, 0), (h, -h, 0), (h, h, 0)), material=mats["cylinder"]))
                O.bodies.append(utils.facet(((-h, -h, 0), (h, h, 0), (-h, h, 0)), material=mats["cylinder"]))
            a = O.bodies.append(utils.sphere((0.01, 0.003, ri + gap0), ri, material=mats[kind_i]))
            O.bodies[a].state.vel = (0.0, 0.0, -v0)

            def gap_and_vn():
                return O.bodies[a].state.pos[2] - ri, float(O.bodies[a].state.vel[2])
        O.engines = _engines(sc, frict, (0.0, 0.0, 0.0))
        O.dt = dt
        t_prev, g_prev = O.time, gap_and_vn()[0]
        t_in = None
        max_overlap = 0.0
        phys = None
        limit = 20 * steps_per_contact
        # the contact lasts about t_ref (the fine ODE's): run most of it in one call, then
        # step by step to resolve its end (O.run has a per-call overhead)
        t_ref = V.contact_ode(cp["kn"], cp["gamma_n"], m_eff, clip=True)[1]
        fast_until = 3 + int(0.9 * t_ref / dt)
        while O.iter < limit:
            if t_in is not None and O.iter < fast_until:
                _run(O, min(chunk, fast_until - O.iter))
            else:
                O.step()
            g, vn = gap_and_vn()
            if phys is None:
                for i in O.interactions:
                    if i.isReal:
                        phys = {"kn": i.phys.kn, "cn": i.phys.cn, "ks": i.phys.ks, "cs": i.phys.cs,
                                "tan_phi": i.phys.tangensOfFrictionAngle}
            if t_in is None and g < 0.0:
                t_in = t_prev + (O.time - t_prev) * g_prev / (g_prev - g)
            if g < 0.0:
                max_overlap = max(max_overlap, -g)
            if t_in is not None and g >= 0.0:
                t_out = t_prev + (O.time - t_prev) * g_prev / (g_prev - g)
                return {"restitution": vn / v0, "contact_time": t_out - t_in, "dt": dt,
                        "steps": int(O.iter), "max_overlap": max_overlap, "t_c_analytic": t_c,
                        "yade_phys": phys, "m_eff": m_eff}
            t_prev, g_prev = O.time, g
    raise RuntimeError(f"YADE collision {pair}: the contact did not end in {limit} steps")


def _unit_wall_velocity(c, sgn):
    e = sgn * np.array([-c[1], c[0], 0.0])
    return e / np.linalg.norm(e)


def yade_slide(wall, wall_speed=0.5, window=(0.002, 0.012), dt=2e-6, sample_every=10, mu=None):
    """A grain sliding on a spinning wall in stock YADE (the set-up of ``validate.slide``).

    ``plate``: ``accel`` is the slope of the velocity along the wall velocity over
    ``window``, as in validate. ``cylinder``: the shell is a polygon of flats (N =
    ``shell_segments(0.5 m, d)``), turned so a flat's middle is under the grain at t = 0.
    Under a fixed point a rotating flat falls away at ``R Ω²`` and the next flat's corner
    then kicks it back up once per flat passage ``T = 2π/(N Ω)``; the grain's normal force
    (hence μ F_n) is ``m (g − R Ω²)`` between kicks and ``m g`` only on average over a
    passage. ``accel`` is therefore the mean acceleration ``Δv/T`` over exactly one passage
    from ``window[0]`` (the floor's tilt under the grain also averages to zero over it);
    ``accel_fit_window`` is validate's straight-line fit over ``window`` (which holds the kick
    at T/2), ``accel_between_corners`` the fit from ``window[0]`` to just before the kick and
    ``expected_between_corners`` its analytic value μ (g − R Ω²) − g Ω t̄ (t̄ the fit's mean
    time: the flat's mean tilt under the grain there).

    Returns also ``expected`` (μ g), ``slip_min`` [m/s], ``omega``, ``segments``,
    ``overlap`` [m], ``corner_time`` [s], ``passage_time`` [s]."""
    import_yade()
    from yade import utils

    overrides = {"contact": {"tangential": "spring_slider"}}
    if mu is not None:
        overrides["walls"] = {"plates" if wall == "plate" else "cylinder": {"mu": mu}}
    cfg = RunConfig(overrides)
    D = cfg.d
    r = D / 2
    m = cfg.masses()[0]
    key = "plates" if wall == "plate" else "cylinder"
    cp = cfg.contact(key)
    delta = m * G / cp["kn"]
    out = {"expected": cp["mu"] * G, "overlap": delta, "mu": cp["mu"], "segments": None}
    with _Scene() as sc:
        O, W = sc.O, sc.W
        mats, frict = _materials(sc, cfg, ["large", "small", key])
        if wall == "plate":
            rho_c = 0.05
            wall_ids = [O.bodies.append(utils.wall((0, 0, 0), axis=2, sense=1, material=mats["plates"]))]
            pos = (rho_c, 0.0, r - delta)
            gravity = (0.0, 0.0, -G)
        elif wall == "cylinder":
            rho_c, L = 0.5, 0.05
            N = shell_segments(rho_c, D)
            # vertices at π/N + 2πi/N: with N a multiple of 4 a flat's middle is at −π/2
            wall_ids = list(O.bodies.append(shell_facets(rho_c, L, N, 1, mats["cylinder"],
                                                         phase=math.pi / N)))
            pos = (0.0, -(rho_c - r + delta), 0.02)
            gravity = (0.0, -G, 0.0)
            out["segments"] = N
        else:
            raise ValueError(f"wall must be 'plate' or 'cylinder', not {wall!r}")
        omega = wall_speed / rho_c
        out["omega"] = omega
        g = O.bodies.append(utils.sphere(pos, r, material=mats["large"]))
        O.bodies[g].state.blockedDOFs = "XYZ"
        rot = W.RotationEngine(ids=wall_ids, rotationAxis=(0, 0, 1), rotateAroundZero=True,
                               zeroPoint=(0, 0, 0), angularVelocity=omega)
        O.engines = _engines(sc, frict, gravity, extra=[rot])
        O.dt = dt

        n0 = int(round(window[0] / dt))
        n1 = int(round(window[1] / dt))
        n_end = n1
        if wall == "cylinder":
            out["passage_time"] = 2 * math.pi / (N * omega)
            out["corner_time"] = math.pi / (N * omega)
            n_end = max(n1, n0 + int(round(out["passage_time"] / dt)))
        _run(O, n0)
        e0 = None
        ts, vp, slips = [], [], []
        k = n0
        while True:
            st = O.bodies[g].state
            x = np.array(list(st.pos))
            v = np.array(list(st.vel))
            c, nrm = V.wall_contact(x, wall, rho_c)
            e = _unit_wall_velocity(c, 1.0)
            if e0 is None:
                e0, v_start, t_start = e, v, O.time
            ts.append(O.time)
            vp.append(float(np.dot(v, e)))
            slip = omega * np.array([-c[1], c[0], 0.0]) - v
            slips.append(float(np.linalg.norm(slip - np.dot(slip, nrm) * nrm)))
            if k >= n_end:
                break
            step = min(sample_every, n_end - k)
            _run(O, step)
            k += step
    ts, vp = np.array(ts), np.array(vp)

    def fit(lo, hi):
        sel = (ts >= lo - 1e-12) & (ts <= hi + 1e-12)
        return float(np.polyfit(ts[sel] - ts[sel].mean(), vp[sel], 1)[0]), float(ts[sel].mean())

    out["accel_fit_window"] = fit(window[0], window[1])[0]
    out["slip_min"] = min(slips)
    if wall == "plate":
        out["accel"] = out["accel_fit_window"]
    else:
        out["accel"] = float(np.dot(v - v_start, e0)) / (ts[-1] - t_start)
        out["accel_window"] = (t_start, float(ts[-1]))
        hi = out["corner_time"] - 0.3e-3
        a, tbar = fit(window[0], hi)
        out["accel_between_corners"] = a
        out["expected_between_corners"] = cp["mu"] * (G - rho_c * omega**2) - G * omega * tbar
    return out


# ----------------------------------------------------------------------------------------
# native, law selectable (validate's set-ups)

def _native_params(tangential):
    p = _drumdem.SimParams()
    p.threads = 1
    p.tangential = getattr(_drumdem.TangentialLaw, tangential)
    return p


def native_collide(pair, clip=True, tangential="spring_slider", steps_per_contact=1000, v0=0.1,
                   refine=100):
    """``validate.collide`` with the tangential law selectable (a head-on collision has no
    tangential motion, so the law must not matter: the tests check it is bit-identical)."""
    return V.collide(pair, clip, steps_per_contact=steps_per_contact, v0=v0, refine=refine,
                     params=_native_params(tangential))


def native_slide(wall, tangential="spring_slider", **kw):
    """``validate.slide`` with the tangential law selectable."""
    return V.slide(wall, params=_native_params(tangential), **kw)


# ----------------------------------------------------------------------------------------

def _rel(a, b):
    return abs(a - b) / abs(b)


def check_pair(pair):
    """``restitution_<pair>_clip`` in both engines against the fine-ODE reference."""
    cfg = _default_config()
    cp = _pair_constants(cfg, pair)
    m_eff = _pair_masses(cfg)[pair]
    expected, t_ref = V.contact_ode(cp["kn"], cp["gamma_n"], m_eff, clip=True)
    y = yade_collide(pair)
    native_pair = {"dfacet": "dwall", "sfacet": "swall"}.get(pair, pair)
    n = native_collide(native_pair, clip=True)
    return {"name": f"restitution_{pair}_clip", "unit": "", "expected": expected,
            "yade": y["restitution"], "native": n["restitution"],
            "yade_vs_native": _rel(y["restitution"], n["restitution"]),
            "yade_vs_expected": _rel(y["restitution"], expected),
            "native_vs_expected": _rel(n["restitution"], expected),
            "contact_time_expected": t_ref, "contact_time_yade": y["contact_time"],
            "contact_time_native": n["contact_time"],
            "pass": bool(_rel(y["restitution"], n["restitution"]) <= TOL_AGREE_RESTITUTION
                         and _rel(y["restitution"], expected) <= V.TOL_RESTITUTION),
            "yade_phys": y["yade_phys"], "m_eff": m_eff,
            "native_pair": native_pair}


def check_slide(wall):
    """``slide_<wall>_accel`` in both engines (spring–slider) against μ g."""
    y = yade_slide(wall)
    n = native_slide(wall)
    return {"name": f"slide_{wall}_accel", "unit": "m/s²", "expected": y["expected"],
            "yade": y["accel"], "native": n["accel"],
            "yade_vs_native": _rel(y["accel"], n["accel"]),
            "yade_vs_expected": _rel(y["accel"], y["expected"]),
            "native_vs_expected": _rel(n["accel"], n["expected"]),
            "pass": bool(_rel(y["accel"], n["accel"]) <= TOL_AGREE_SLIDE
                         and _rel(y["accel"], y["expected"]) <= V.TOL_SLIDE),
            "segments": y["segments"], "slip_min_yade": y["slip_min"], "slip_min_native": n["slip_min"],
            "yade_accel_fit_window": y["accel_fit_window"],
            "yade_accel_between_corners": y.get("accel_between_corners"),
            "yade_expected_between_corners": y.get("expected_between_corners")}


def compare(pairs=YADE_PAIRS, walls=("plate", "cylinder")):
    """Every check in both engines: a list of records (name, expected, yade, native, ...)."""
    return [check_pair(p) for p in pairs] + [check_slide(w) for w in walls]


if __name__ == "__main__":  # /usr/bin/python3 -m drumdem.backends.yade_checks
    import json
    import sys

    recs = compare()
    for r in recs:
        print(f"{r['name']:28s} expected {r['expected']:.6g}  yade {r['yade']:.6g}  native {r['native']:.6g}"
              f"  |yade-native|/native {r['yade_vs_native']:.2e}  {'ok' if r['pass'] else 'FAIL'}",
              file=sys.stderr)
    print(json.dumps(recs, indent=1, default=float))
