"""LAMMPS's own restitution, sliding and tangential-force measurements, the set-ups of
:mod:`drumdem.validate`, with the LAMMPS backend's law and walls, against the same physics
references (analytic e_n and t_c, the clipped contact ODE, μ g), plus the facts about this
LAMMPS build that the backend relies on (README, section LAMMPS).

All set-ups run in one serial ``lmp`` process (one deck, ``clear`` between set-ups, about a
second): :func:`run_checks` writes the deck, runs it and parses what it prints.

- ``collide(pair, clip)``: head-on, no gravity, paper constants (a default RunConfig, clip as
  asked), ``dt = t_c/1000`` of that pair, approach speed ``v0``; ``dd``/``ds``/``ss`` two
  grains with total momentum zero, ``dwall``/``swall`` a grain falling on a plane region
  z = 0 at rest (``fix wall/gran/region``, the plates' constants). Restitution: normal
  relative speed after/before; contact time: the overlap's entry and exit interpolated
  linearly in the gap between steps (as validate.collide).
- ``slide(wall)``: a ``d`` grain with rotations blocked (``fix nve``), at rest at the
  equilibrium overlap on a spinning wall: the plane z = 0 (5 cm off the axis, gravity into
  the plate) or the bottom of the cylinder region R = 0.5 m; wall speed 0.5 m/s. Slope of its
  velocity along Ω ẑ × r over 2–12 ms: μ g while it slides.
- ``carried(wall)``: the same grain on a wall turning so slowly that the viscous branch holds
  it: it moves at exactly Ω r (the wall velocity's magnitude).
- ``probe``: ``run 0`` forces of a dd contact and a plate contact with a tangential slip of
  4 mm/s (viscous branch): F_t/v_t = γ_t = x_γt γ_n; a spin instead of a slip gives the
  contact-point velocity's lever arm (r) and the torque's (r − δ/2).
- ``shear_fix_<x|z>``: the grain at the bottom of ``fix wall/gran ... zcylinder R shear <dim>
  v`` (LAMMPS's own moving-wall option): measured, ``shear x`` gives no wall velocity at all
  (the grain stays at rest), ``shear z`` slides the cylinder along its axis (the grain
  accelerates at μ g along z): no rotating cylinder is possible with that fix.
- ``chunked``: the plate slide run as 1-step runs with set-up (``pre yes``) and without
  (``pre no``): the speed gained (about 15 % of μ g t with set-up: the set-up's force pass
  sees the region at rest).
"""
from __future__ import annotations

import math
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from .. import validate as V
from ..config import G, RunConfig
from .lammps import MPI_LOCAL_ENV, _f, _model, find_lmp, pair_constants, wall_constants

__all__ = ["PAIRS", "run_checks", "checks", "TOL_RESTITUTION", "TOL_SLIDE"]

PAIRS = ("dd", "ds", "ss", "dwall", "swall")
TOL_RESTITUTION = V.TOL_RESTITUTION
TOL_CONTACT_TIME = V.TOL_CONTACT_TIME
TOL_SLIDE = V.TOL_SLIDE
V0 = 0.1
STEPS_PER_CONTACT = 1000
CHUNKED_STEPS = 100


def _config(clip=True):
    return RunConfig({"contact": {"clip": bool(clip)}})


def _head(cfg):
    """Box, law and walls shared by the set-ups (after ``clear``)."""
    law, clip = cfg["contact"]["tangential"], cfg["contact"]["clip"]
    lines = ["clear", "units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
             "newton off", "comm_modify vel yes",
             "region box block -0.7 0.7 -0.7 0.7 -0.2 0.2 units box", "create_box 2 box",
             "pair_style granular"]
    for k, c in pair_constants(cfg).items():
        lines.append(f"pair_coeff {c['types'][0]} {c['types'][1]} {_model(c, law, clip)}")
    lines += ["neighbor 0.0005 bin", "neigh_modify delay 0 every 1 check yes"]
    return lines


def _grain(i, typ, x, y, z, diameter, rho):
    return [f"create_atoms {typ} single {_f(x)} {_f(y)} {_f(z)} units box",
            f"set atom {i} diameter {_f(diameter)} density {_f(rho)}"]


def _collide_deck(pair, clip):
    cfg = _config(clip)
    ri, ki, rj, kj = V._pair_geometry(pair)
    m_eff = cfg.pair_masses()[pair]
    wall = rj is None
    c = cfg.contact("plates" if wall else {"dd": "dd", "ds": "ds", "ss": "ss"}[pair])
    t_c = V.analytic_contact_time(c["kn"], c["gamma_n"], m_eff)
    dt = t_c / STEPS_PER_CONTACT
    gap0 = 2.5 * V0 * dt
    rho = cfg.density
    lines = _head(cfg)
    name = f"collide_{pair}_{'clip' if clip else 'noclip'}"
    if wall:
        wc = wall_constants(cfg)[f"{'d' if ki == 0 else 's'}_plates"]
        lines += _grain(1, ki + 1, 0.0, 0.0, ri + gap0, 2 * ri, rho)
        lines += ["velocity all set 0 0 0", f"set atom 1 vz {_f(-V0)}",
                  "region p plane 0 0 0 0 0 1 side in units box",
                  f"fix w all wall/gran/region granular {_model(wc, cfg['contact']['tangential'], clip)} region p",
                  f"variable gap equal z[1]-{_f(ri)}", "variable vn equal vz[1]"]
    else:
        lines += _grain(1, ki + 1, 0.0, 0.0, 0.1, 2 * ri, rho)
        lines += _grain(2, kj + 1, ri + rj + gap0, 0.0, 0.1, 2 * rj, rho)
        lines += ["velocity all set 0 0 0", f"set atom 1 vx {_f(V0 / 2)}", f"set atom 2 vx {_f(-V0 / 2)}",
                  f"variable gap equal x[2]-x[1]-{_f(ri + rj)}", "variable vn equal vx[2]-vx[1]"]
    every = 1 if (pair == "dd" and not clip) else 250   # per step only where t_c is measured
    lines += ["fix integrate all nve/sphere", f"timestep {_f(dt)}",
              "thermo_style custom step v_gap v_vn", "thermo_modify format float %.17g", f"thermo {every}",
              f'print "@@BEGIN {name}"', f"run {3 * STEPS_PER_CONTACT // 2}", f'print "@@END {name}"']
    return name, lines, {"dt": dt, "t_c": t_c, "m_eff": m_eff, "kn": c["kn"], "gamma_n": c["gamma_n"]}


def _slide_geometry(wall, cfg, speed=0.5):
    r = cfg.d / 2
    m = cfg.masses()[0]
    c = cfg.contact("plates" if wall == "plate" else "cylinder")
    delta = m * G / c["kn"]
    if wall == "plate":
        rho_c = 0.05
        pos = (rho_c, 0.0, r - delta)
        region = "region w plane 0 0 0 0 0 1 side in units box rotate v_theta 0 0 0 0 0 1"
        gravity = f"fix g all gravity {G:g} vector 0 0 -1"
    else:
        rho_c = 0.5
        pos = (0.0, -(rho_c - r + delta), 0.02)
        region = f"region w cylinder z 0 0 {_f(rho_c)} INF INF side in units box rotate v_theta 0 0 0 0 0 1"
        gravity = f"fix g all gravity {G:g} vector 0 -1 0"
    return pos, region, gravity, speed / rho_c, c, m


def _slide_deck(wall, name, speed=0.5, mode="single", steps=6000, dt=2e-6, every=10, use_shear_fix=False):
    cfg = _config(True)
    pos, region, gravity, omega, c, m = _slide_geometry(wall, cfg, speed)
    law = cfg["contact"]["tangential"]
    wc = wall_constants(cfg)["d_plates" if wall == "plate" else "d_cylinder"]
    lines = _head(cfg) + _grain(1, 1, *pos, cfg.d, cfg.density)
    lines += ["velocity all set 0 0 0", gravity, f"variable theta equal {_f(omega)}*time"]
    if use_shear_fix:  # LAMMPS's own moving-wall option, 'shear <dim> v' (dim given here)
        lines.append(f"fix w all wall/gran granular {_model(wc, law, True)} zcylinder 0.5 "
                     f"shear {use_shear_fix} {_f(speed)}")
    else:
        lines += [region, f"fix w all wall/gran/region granular {_model(wc, law, True)} region w"]
    lines += ["fix integrate all nve", f"timestep {_f(dt)}",
              "variable px equal x[1]", "variable py equal y[1]", "variable pz equal z[1]",
              "variable qx equal vx[1]", "variable qy equal vy[1]", "variable qz equal vz[1]",
              "thermo_style custom step v_px v_py v_pz v_qx v_qy v_qz",
              "thermo_modify format float %.17g", f"thermo {every}", f'print "@@BEGIN {name}"']
    if mode == "single":
        lines.append(f"run {steps}")
    else:  # 1-step runs, with or without set-up (needs a deck file: jump SELF)
        pre = "yes" if mode == "pre_yes" else "no"
        lines += ["thermo 0", f"variable i_{name} loop {steps}", f"label loop_{name}",
                  f"run 1 pre {pre} post no", f"next i_{name}", f"jump SELF loop_{name}"]
        lines += ["thermo_style custom step v_px v_py v_pz v_qx v_qy v_qz", "run 0"]
    lines.append(f'print "@@END {name}"')
    return lines, {"omega": omega, "dt": dt, "mu": c["mu"], "m": m, "every": every}


def _probe_deck():
    """Forces of a dd pair and a plate contact with a 4 mm/s slip, or a 1 rad/s spin."""
    cfg = _config(True)
    law = cfg["contact"]["tangential"]
    wc = wall_constants(cfg)["d_plates"]
    d, rho, delta = cfg.d, cfg.density, 1e-4
    lines = []
    for case, vy, w in (("slip", 0.004, 0.0), ("spin", 0.0, 1.0)):
        lines += _head(cfg) + _grain(1, 1, 0.0, 0.0, 0.1, d, rho) + _grain(2, 1, d - delta, 0.0, 0.1, d, rho)
        lines += ["velocity all set 0 0 0", f"set atom 2 vy {_f(vy)}", f"set atom 1 omega 0 0 {_f(w)}",
                  "fix integrate all nve/sphere", "timestep 1e-7",
                  "compute tq all property/atom tqz", "variable f1 equal fy[1]", "variable t1 equal c_tq[1]",
                  "thermo_style custom step v_f1 v_t1",
                  "thermo_modify format float %.17g", f'print "@@BEGIN probe_pair_{case}"', "run 0",
                  f'print "@@END probe_pair_{case}"']
        lines += _head(cfg) + _grain(1, 1, 0.0, 0.0, d / 2 - delta, d, rho)
        lines += ["velocity all set 0 0 0", f"set atom 1 vy {_f(-vy)}", f"set atom 1 omega {_f(w)} 0 0",
                  "region p plane 0 0 0 0 0 1 side in units box",
                  f"fix w all wall/gran/region granular {_model(wc, law, True)} region p",
                  "fix integrate all nve/sphere", "timestep 1e-7",
                  "compute tq all property/atom tqx", "variable f1 equal fy[1]", "variable t1 equal c_tq[1]",
                  "thermo_style custom step v_f1 v_t1",
                  "thermo_modify format float %.17g", f'print "@@BEGIN probe_plate_{case}"', "run 0",
                  f'print "@@END probe_plate_{case}"']
    return lines, {"delta": delta, "slip": 0.004, "spin": 1.0, "r": d / 2}


def _sections(text):
    out, cur, name = {}, None, None
    for line in text.splitlines():
        if line.startswith("@@BEGIN "):
            name, cur = line.split(None, 1)[1], []
        elif line.startswith("@@END "):
            out[name] = np.array(cur, dtype=float) if cur else np.zeros((0, 0))
            name, cur = None, None
        elif cur is not None:
            parts = line.split()
            if parts and parts[0].isdigit():
                try:
                    cur.append([float(p) for p in parts])
                except ValueError:
                    pass
    return out


def _crossings(t, gap):
    """(t_in, t_out) of the first overlap, linear in the gap between steps."""
    neg = np.nonzero(gap < 0)[0]
    if not len(neg):
        raise RuntimeError("no contact")
    a = neg[0]
    t_in = t[a - 1] + (t[a] - t[a - 1]) * gap[a - 1] / (gap[a - 1] - gap[a])
    after = np.nonzero(gap[a:] >= 0)[0]
    if not len(after):
        return t_in, math.nan
    b = a + after[0]
    t_out = t[b - 1] + (t[b] - t[b - 1]) * gap[b - 1] / (gap[b - 1] - gap[b])
    return t_in, t_out


def run_checks(workdir=None, timeout=300) -> dict:
    """Run every set-up in one ``lmp`` process; returns the raw measurements by name."""
    deck, meta = [], {}
    for pair in PAIRS:
        for clip in (True, False):
            name, lines, m = _collide_deck(pair, clip)
            deck += lines
            meta[name] = m
    for wall in ("plate", "cylinder"):
        lines, m = _slide_deck(wall, f"slide_{wall}")
        deck += lines
        meta[f"slide_{wall}"] = m
        lines, m = _slide_deck(wall, f"carried_{wall}", speed=5e-6, steps=5000, every=100)
        deck += lines
        meta[f"carried_{wall}"] = m
    for dim in ("x", "z"):
        lines, m = _slide_deck("cylinder", f"shear_fix_{dim}", steps=5000, every=100, use_shear_fix=dim)
        deck += lines
        meta[f"shear_fix_{dim}"] = m
    for mode in ("pre_yes", "pre_no"):
        lines, m = _slide_deck("plate", f"chunked_{mode}", mode=mode, steps=CHUNKED_STEPS)
        deck += lines
        meta[f"chunked_{mode}"] = m
    lines, m = _probe_deck()
    deck += lines
    meta["probe"] = m
    with tempfile.TemporaryDirectory(prefix="drumdem-lammps-checks-", dir=workdir) as tmp:
        path = Path(tmp) / "in.checks"
        path.write_text("\n".join(deck) + "\n")
        res = subprocess.run([find_lmp(), "-nocite", "-log", "none", "-echo", "none", "-in", str(path)],
                             cwd=tmp, capture_output=True, text=True, timeout=timeout,
                             env={"OMP_NUM_THREADS": "1", "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
                                  **MPI_LOCAL_ENV})
    if res.returncode != 0:
        err = [l for l in res.stdout.splitlines() if l.startswith("ERROR")]
        raise RuntimeError(f"LAMMPS checks failed: {err[0] if err else res.stderr[-500:]}")
    return {"sections": _sections(res.stdout), "meta": meta}


def _record(name, measured, expected, tol, unit="", **extra):
    rel = abs(measured - expected) / abs(expected)
    return {"name": name, "measured": float(measured), "expected": float(expected),
            "pass": bool(rel <= tol), "tolerance": tol, "unit": unit, "relative_error": float(rel), **extra}


def checks(raw=None) -> list:
    """The records (validate's names, measured in LAMMPS, against the physics), plus the
    facts: ``gamma_t_pair``/``gamma_t_plate`` [kg/s], ``lever_arm_*`` [m],
    ``carried_<wall>_speed``, ``shear_fix_speed``, ``chunked_pre_yes_gain``."""
    raw = raw or run_checks()
    sec, meta = raw["sections"], raw["meta"]
    out = []
    for pair in PAIRS:
        for clip in (True, False):
            name = f"collide_{pair}_{'clip' if clip else 'noclip'}"
            m, rows = meta[name], sec[name]
            t, gap, vn = rows[:, 0] * m["dt"], rows[:, 1], rows[:, 2]
            e = vn[-1] / V0
            if clip:
                ref = V.contact_ode(m["kn"], m["gamma_n"], m["m_eff"], clip=True)[0]
            else:
                ref = V.analytic_restitution(m["kn"], m["gamma_n"], m["m_eff"])
            out.append(_record(f"restitution_{pair}_{'clip' if clip else 'noclip'}", e, ref,
                               TOL_RESTITUTION, dt=m["dt"]))
            if pair == "dd" and not clip:
                t_in, t_out = _crossings(t, gap)
                out.append(_record("contact_time_dd_noclip", t_out - t_in,
                                   V.analytic_contact_time(m["kn"], m["gamma_n"], m["m_eff"]),
                                   TOL_CONTACT_TIME, "s"))
    for wall in ("plate", "cylinder"):
        m, rows = meta[f"slide_{wall}"], sec[f"slide_{wall}"]
        t = rows[:, 0] * m["dt"]
        x, v = rows[:, 1:4], rows[:, 4:7]
        c = x.copy()
        if wall == "plate":
            c[:, 2] = 0.0
        e = np.column_stack([-c[:, 1], c[:, 0], np.zeros(len(c))])
        e /= np.linalg.norm(e, axis=1)[:, None]
        vp = np.einsum("ij,ij->i", v, e)
        win = (t >= 0.002 - 1e-12) & (t <= 0.012 + 1e-12)
        slope = float(np.polyfit(t[win] - t[win].mean(), vp[win], 1)[0])
        out.append(_record(f"slide_{wall}_accel", slope, m["mu"] * G, TOL_SLIDE, "m/s²", omega=m["omega"]))
        m, rows = meta[f"carried_{wall}"], sec[f"carried_{wall}"]
        speed = float(np.linalg.norm(rows[-1, 4:7]))
        rho = 0.05 if wall == "plate" else 0.5
        out.append(_record(f"carried_{wall}_speed", speed, m["omega"] * rho, 1e-3, "m/s",
                           what="a grain held by the viscous branch moves with the wall: Ω r"))
    for dim in ("x", "z"):
        m, rows = meta[f"shear_fix_{dim}"], sec[f"shear_fix_{dim}"]
        t = (rows[-1, 0] - rows[0, 0]) * m["dt"]
        acc = (rows[-1, 4:7] - rows[0, 4:7]) / t
        out.append({"name": f"shear_fix_{dim}_accel", "measured": acc.tolist(), "expected": None, "unit": "m/s²",
                    "pass": True, "what": f"fix wall/gran ... zcylinder 0.5 shear {dim} 0.5: acceleration of a "
                                          "d grain at the bottom (0, -R) of the cylinder, gravity -y"})
    gains = {}
    for mode in ("pre_yes", "pre_no"):
        m, rows = meta[f"chunked_{mode}"], sec[f"chunked_{mode}"]
        gains[mode] = float(np.linalg.norm(rows[-1, 4:7]))
    expected_gain = meta["chunked_pre_no"]["mu"] * G * CHUNKED_STEPS * meta["chunked_pre_no"]["dt"]
    out.append(_record("chunked_pre_no_gain", gains["pre_no"], expected_gain, 0.05, "m/s",
                       what=f"{CHUNKED_STEPS} one-step runs without set-up on the spinning plate: μ g × steps × dt"))
    out.append({"name": "chunked_pre_yes_gain", "measured": gains["pre_yes"], "expected": 0.0, "unit": "m/s",
                "pass": bool(gains["pre_yes"] < 0.5 * expected_gain),
                "what": "the same with set-up (pre yes): the set-up's force pass sees the walls at "
                        "rest, so most of each run's drag is lost"})
    pm = meta["probe"]
    cfg = _config(True)
    for where, gamma in (("pair", cfg.contact("dd")["gamma_t"]), ("plate", cfg.contact("plates")["gamma_t"])):
        f_slip, tq_slip = sec[f"probe_{where}_slip"][-1, 1:3]
        out.append(_record(f"gamma_t_{where}", abs(f_slip) / pm["slip"], gamma, 1e-9, "kg/s",
                           what="F_t / v_t of a 4 mm/s slip, viscous branch: x_γt γ_n"))
        f_spin, tq_spin = sec[f"probe_{where}_spin"][-1, 1:3]
        v_contact = abs(f_spin) / gamma   # the slip the spin gives at the contact point
        out.append(_record(f"lever_arm_velocity_{where}", v_contact / pm["spin"], pm["r"], 1e-9, "m",
                           what="contact-point velocity of a 1 rad/s spin / ω: r"))
        out.append(_record(f"lever_arm_torque_{where}", abs(tq_spin / f_spin),
                           pm["r"] - (pm["delta"] / 2 if where == "pair" else 0.0), 1e-9, "m",
                           what="torque / tangential force: r − δ/2 on a pair, r on a wall (native: r)"))
    return out


if __name__ == "__main__":
    import json
    import sys

    recs = checks()
    for r in recs:
        print(f"{r['name']:28s} {r['measured']:.6g}  expected {r['expected']:.6g}  {'ok' if r['pass'] else 'FAIL'}")
    if "--json" in sys.argv:
        print(json.dumps({"checks": recs}))
