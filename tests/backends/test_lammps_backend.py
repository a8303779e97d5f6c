"""The LAMMPS backend (README, section LAMMPS): the deck's constants, LAMMPS's restitution,
sliding and tangential force against the physics (validate's references), the facts about
this LAMMPS build the backend relies on, a tiny drum through the protocol (the same run
folder as a native run, the LAMMPS log kept), two MPI ranks, periodic drums, checkpoints,
kill -9 + --resume, and the faults: lmp or mpirun missing (exit 2, nothing started), a LAMMPS
ERROR mid-run and a killed rank (exit 1, one line naming the cause and the log, no run.json).
The profile cross-check against the native engine is marked slow."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drumdem.config import G, RunConfig
from drumdem.errors import InputError

from _shared import DRUMDEM, ROOT, kill_at_checkpoint, run_cli

LMP = shutil.which("lmp")
pytestmark = pytest.mark.skipif(LMP is None, reason="LAMMPS (lmp) not installed: scripts/setup.sh installs it")
needs_mpi = pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not installed (openmpi-bin)")

TINY = {"run": {"name": "lammps-tiny", "backend": "lammps"},
        "drum": {"R_over_d": 5, "L_over_d": 2, "omega": 2.0},
        "time": {"stiffness": 0.01},
        "protocol": {"transient_rotations": 0.1, "window_rotations": 0.2, "samples_per_rotation": 30},
        "output": {"snapshots": 1}}


def tiny(**sections):
    raw = json.loads(json.dumps(TINY))
    for k, v in sections.items():
        raw.setdefault(k, {}).update(v)
    return RunConfig(raw)


def write_toml(path, cfg_raw):
    lines = []
    for sec, table in cfg_raw.items():
        lines.append(f"[{sec}]")
        for k, v in table.items():
            lines.append(f"{k} = {json.dumps(v)}")
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def drumdem(*args, env=None, **kw):
    return run_cli(*args, env=env, **kw)


# ------------------------------------------------------------------------------------
# the deck

def test_deck_has_the_papers_law_with_absolute_constants():
    from drumdem.backends import lammps as L

    cfg = RunConfig({"time": {"stiffness": 0.01}})
    deck = "\n".join(L.setup_commands(cfg))
    tab = cfg.tangential_table()
    pc = L.pair_constants(cfg)
    for k, types in (("dd", "1 1"), ("ds", "1 2"), ("ss", "2 2")):
        c = pc[k]
        assert c["kn"] == pytest.approx(400.0) and c["gamma_n"] == pytest.approx(0.05)
        assert c["gamma_t"] == tab[k]["gamma_t_used"] and tab[k]["capped"]     # the slip cap at s = 0.01
        assert c["x_gamma_t"] * c["gamma_n"] == pytest.approx(tab[k]["gamma_t_used"], rel=1e-14)
        assert (f"pair_coeff {types} hooke {c['kn']!r} {c['gamma_n']!r} tangential linear_nohistory "
                f"{c['x_gamma_t']!r} 0.3 damping velocity limit_damping") in deck
    wc = L.wall_constants(cfg)
    for region, wall in (("cyl", "cylinder"), ("plate0", "plates"), ("plate1", "plates")):
        for g, group in (("d", "large"), ("s", "small")):
            c = wc[f"{g}_{wall}"]
            assert c["gamma_t"] == tab[f"{g}_{wall}"]["gamma_t_used"]     # per wall × grain kind
            assert (f"fix wall_{region}_{g} {group} wall/gran/region granular hooke {c['kn']!r} "
                    f"{c['gamma_n']!r} tangential linear_nohistory {c['x_gamma_t']!r}") in deck
    assert "fix gravity all gravity 9.81 vector 0 -1 0" in deck
    assert f"timestep {cfg.dt()!r}" in deck
    assert "boundary f f f" in deck and "rotate v_theta 0 0 0 0 0 1" in deck


def test_deck_follows_clip_law_plates_and_periodicity():
    from drumdem.backends import lammps as L

    assert "limit_damping" not in "\n".join(L.setup_commands(RunConfig({"contact": {"clip": False}})))
    sl = RunConfig({"contact": {"tangential": "spring_slider"}})
    ss = "\n".join(L.setup_commands(sl))
    assert f"tangential linear_history {sl.contact('dd')['kt']!r} 0.0 0.3" in ss
    fr = "\n".join(L.setup_commands(RunConfig({"walls": {"plates": {"mu": 0.0}}})))
    assert "region plate0" in fr and fr.count("linear_nohistory 10.0 0.0 damping") == 4   # 2 plates × 2 kinds
    per = "\n".join(L.setup_commands(RunConfig({"drum": {"periodic": True}}), ranks=2))
    assert "boundary f f p" in per and "plate" not in per
    assert "processors * 1 1" in per and "balance" in per


def test_constants_lammps_cannot_take_are_refused_naming_the_key():
    from drumdem.backends import lammps as L

    with pytest.raises(InputError) as e:
        L.check_lammps(RunConfig({"contact": {"gamma_n": 0.0}}))
    assert e.value.key == "contact.gamma_n" and "x_γt" in e.value.rule


def test_data_file_and_dump_round_trip_exactly(tmp_path):
    from drumdem.backends import lammps as L

    rng = np.random.default_rng(3)
    x = rng.normal(size=(5, 3)) * 1e-2
    L.write_data(tmp_path / "g.data", x, np.full(5, 0.004), [0, 1, 0, 1, 1], 596.83,
                 (-1, 1, -1, 1, -1, 1), velocities=x * 3, spins=x * 7)
    text = (tmp_path / "g.data").read_text()
    assert "5 atoms" in text and "Velocities" in text
    rows = [l.split() for l in text.split("Atoms # sphere")[1].split("Velocities")[0].strip().splitlines()]
    assert np.array_equal(np.array([[float(v) for v in r[4:]] for r in rows]), x)
    assert [int(r[1]) for r in rows] == [1, 2, 1, 2, 2]


# ------------------------------------------------------------------------------------
# physics and facts, measured in LAMMPS (one lmp process, about a second of CPU)

@pytest.fixture(scope="module")
def checks():
    from drumdem.backends.lammps_checks import checks as run

    return {r["name"]: r for r in run()}


@pytest.mark.parametrize("pair", ["dd", "ds", "ss", "dwall", "swall"])
@pytest.mark.parametrize("clip", ["clip", "noclip"])
def test_restitution_matches_the_physics(checks, pair, clip):
    """noclip: the analytic e_n (so pair granular does not clip by itself); clip: the clipped
    contact ODE (limit_damping); within validate's 0.5 %."""
    r = checks[f"restitution_{pair}_{clip}"]
    assert r["pass"], r


def test_contact_time_and_sliding_match_the_physics(checks):
    for name in ("contact_time_dd_noclip", "slide_plate_accel", "slide_cylinder_accel"):
        assert checks[name]["pass"], checks[name]


def test_region_walls_drag_and_carry_at_the_wall_velocity(checks):
    for wall in ("plate", "cylinder"):
        assert checks[f"carried_{wall}_speed"]["pass"], checks[f"carried_{wall}_speed"]


def test_tangential_damping_is_x_times_gamma_n_and_the_lever_arms(checks):
    for name in ("gamma_t_pair", "gamma_t_plate", "lever_arm_velocity_pair", "lever_arm_velocity_plate",
                 "lever_arm_torque_pair", "lever_arm_torque_plate"):
        assert checks[name]["pass"], checks[name]


def test_fix_wall_gran_shear_cannot_rotate_a_cylinder(checks):
    """LAMMPS's own moving cylinder: shear x gives no wall velocity, shear z slides it axially."""
    ax = checks["shear_fix_x_accel"]["measured"]
    az = checks["shear_fix_z_accel"]["measured"]
    assert np.abs(ax).max() < 1e-6
    assert az[2] == pytest.approx(0.3 * G, rel=1e-3) and abs(az[0]) < 1e-6


def test_a_run_with_set_up_loses_the_rotating_walls_drag(checks):
    assert checks["chunked_pre_no_gain"]["pass"], checks["chunked_pre_no_gain"]
    assert checks["chunked_pre_yes_gain"]["pass"], checks["chunked_pre_yes_gain"]


# ------------------------------------------------------------------------------------
# the engine

def test_tiny_drum_fills_settles_and_rotates_with_every_grain_inside():
    from drumdem.backends.lammps import LammpsEngine

    cfg = tiny()
    with LammpsEngine(cfg, 1) as e:
        assert e.fill(1) == cfg.grain_count()
        e.advance(0.3)
        ke = e.diagnostics()["kinetic_energy"] / e.n
        assert ke < 1e-2 * cfg.masses()[0] * G * cfg.d
        e.set_omega(2.0)
        t0 = e.time
        e.advance(0.5)
        assert e.time == pytest.approx(t0 + round(0.5 / e.dt) * e.dt, rel=1e-12)
        d = e.diagnostics()
        assert d["outside"] == 0 and d["n"] == cfg.grain_count() and d["contacts"] > e.n
        assert 0 < d["max_overlap"] < 0.05 * cfg.d and d["max_overlap_seen"] >= d["max_overlap"]
        # the bed is dragged counter-clockwise: its mean x velocity at the bottom is > 0
        p, v = e.positions(), e.velocities()
        low = p[:, 1] < -0.5 * cfg.R
        assert v[low, 0].mean() > 0
        info = e.info()
        assert info["backend"] == "lammps" and info["lammps_version"].startswith("29 Sep 2021")
        assert Path(info["log"]).exists()


def test_first_batch_is_the_native_insertion():
    from drumdem import _drumdem as E
    from drumdem.backends.lammps import LammpsEngine
    from drumdem.engine import kinds_and_radii

    cfg = tiny(drum={"R_over_d": 6, "L_over_d": 3})
    kinds, radii = kinds_and_radii(cfg, np.random.default_rng(4))
    helper = E.Simulation(cfg.sim_params(1))
    placed = helper.insert_random(radii, kinds, 4 * 1000003, 2000, 1e-3 * cfg.d)
    with LammpsEngine(cfg, 1) as e:
        e.fill(4)
        assert np.array_equal(e.kinds(), kinds) and np.array_equal(e.radii(), radii)
        # the first batch as the native engine places it, written for LAMMPS exactly (%.17g)
        text = (e.workdir / "grains_000.data").read_text()
        rows = np.array([[float(v) for v in l.split()[4:7]]
                         for l in text.split("Atoms # sphere")[1].strip().splitlines()[:placed]])
        assert np.array_equal(rows, helper.positions()[:placed])


def test_periodic_drum_keeps_every_grain_inside():
    from drumdem.backends.lammps import LammpsEngine

    cfg = tiny(drum={"periodic": True})
    with LammpsEngine(cfg, 1) as e:
        e.fill(2)
        e.advance(0.3)
        e.set_omega(2.0)
        e.advance(0.3)
        d = e.diagnostics()
        p = e.positions()
        assert d["outside"] == 0 and np.all((p[:, 2] >= 0) & (p[:, 2] < cfg.L))
        assert e.info()["periodic"] and "boundary f f p" in Path(e.info()["deck"]).read_text()


def test_checkpoint_restores_the_exact_state_and_continues():
    from drumdem.backends.lammps import LammpsEngine

    cfg = tiny()
    with LammpsEngine(cfg, 1) as e, LammpsEngine(cfg, 1) as f:
        e.fill(1)
        e.advance(0.2)
        e.set_omega(2.0)
        e.advance(0.05)
        st = e.state()
        assert all(isinstance(v, np.ndarray) and np.issubdtype(v.dtype, np.number) for v in st.values())
        f.restore(st)
        assert f.time == e.time and f.steps == e.steps and f.omega == 2.0
        assert np.array_equal(f.positions(), e.positions()) and np.array_equal(f.velocities(), e.velocities())
        assert np.array_equal(f.angular_velocities(), e.angular_velocities())
        e.advance(0.01)
        f.advance(0.01)
        assert f.time == e.time
        # the same physical state; not bit for bit: the restart's first force pass takes the
        # damping with the full-step velocities, the uninterrupted one had the half-step ones
        assert np.abs(f.positions() - e.positions()).max() < 1e-3 * cfg.d


def test_lammps_error_raises_one_line_naming_it_and_the_log():
    from drumdem.backends.lammps import LammpsEngine, LammpsError

    e = LammpsEngine(tiny(), 1)
    with pytest.raises(LammpsError) as err:
        e._call(["no_such_lammps_command 1 2"])
    msg = str(err.value)
    assert "\n" not in msg and "ERROR" in msg and "no_such_lammps_command" in msg
    assert str(e.log_path) in msg and e.log_path.exists()   # kept: LAMMPS failed
    e.close()
    assert e.workdir.exists()
    shutil.rmtree(e.workdir)


@needs_mpi
def test_two_ranks_run_a_tiny_drum():
    from drumdem.backends.lammps import LammpsEngine

    cfg = tiny()
    with LammpsEngine(cfg, 2) as e:
        assert e.info()["ranks"] == 2 and "-np" in e.info()["command"]
        e.fill(1)
        e.advance(0.1)
        e.set_omega(2.0)
        e.advance(0.1)
        d = e.diagnostics()
        assert d["n"] == cfg.grain_count() and d["outside"] == 0
        assert d["kinetic_energy"] / e.n < 0.1 * cfg.masses()[0] * G * cfg.d
        assert "2 by 1 by 1 MPI processor grid" in Path(e.info()["log"]).read_text()


# ------------------------------------------------------------------------------------
# the command line and the run folder

@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The tiny drum through ./drumdem run with both backends."""
    tmp = tmp_path_factory.mktemp("lammps-runs")
    cfg = write_toml(tmp / "tiny.toml", TINY)
    out = {}
    for backend in ("lammps", "native"):
        r = drumdem("run", cfg, "--backend", backend, "--out", str(tmp / backend), "--quiet", "--log-every", "0")
        assert r.returncode == 0, r.stderr
        out[backend] = tmp / backend
    out["toml"] = cfg
    return out


def test_run_folder_is_the_native_format_plus_the_lammps_log(runs):
    def files(p):
        return {str(f.relative_to(p)) for f in p.rglob("*") if f.is_file() and not f.name.startswith(".")}
    lam, nat = files(runs["lammps"]), files(runs["native"])
    assert {f for f in lam if not f.startswith("lammps/")} == nat
    assert {"lammps/log.lammps", "lammps/in.lammps"} <= lam
    rec = json.loads((runs["lammps"] / "run.json").read_text())
    ref = json.loads((runs["native"] / "run.json").read_text())
    assert set(rec) - {"warnings"} == set(ref) - {"warnings"}
    assert rec["engine"]["backend"] == "lammps" and rec["config"]["run"]["backend"] == "lammps"
    assert rec["diagnostics"]["outside"] == 0 and rec["protocol"]["settled"]
    assert rec["diagnostics"]["n"] == ref["diagnostics"]["n"]
    assert rec["derived"]["dt"] == ref["derived"]["dt"]
    with open(runs["lammps"] / "profile.csv") as fh:
        assert fh.readline().strip().startswith("x_over_R,y_over_R,y_std_over_R,n_samples")
    log = (runs["lammps"] / "lammps" / "log.lammps").read_text()
    assert "pair_style granular" in log and "Loop time" in log


def test_lmp_missing_is_exit_2_before_anything_starts(tmp_path, runs):
    r = drumdem("run", runs["toml"], "--out", str(tmp_path / "o"), env={"DRUMDEM_LMP": "/nonexistent/lmp"})
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "run.backend" in lines[0] and "/nonexistent/lmp" in lines[0]
    assert not (tmp_path / "o").exists()


def test_mpirun_missing_is_exit_2_before_anything_starts(tmp_path, runs):
    r = drumdem("run", runs["toml"], "--threads", "2", "--out", str(tmp_path / "o"),
                env={"DRUMDEM_MPIRUN": "/nonexistent/mpirun"})
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "engine.lammps_ranks" in lines[0] and "mpirun" in lines[0]
    assert not (tmp_path / "o").exists()


def test_bad_lammps_config_is_exit_2(tmp_path, runs):
    r = drumdem("run", runs["toml"], "--set", "contact.gamma_n=0", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "contact.gamma_n" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


FAKE_LMP = r'''#!/usr/bin/python3
# LAMMPS with a bad command slipped in after the {k}th run command (a LAMMPS ERROR mid-run)
import os, subprocess, sys, threading
p = subprocess.Popen(["stdbuf", "-oL", "{lmp}"] + sys.argv[1:], stdin=subprocess.PIPE, text=True)
threading.Thread(target=lambda: os._exit(p.wait()), daemon=True).start()
runs = 0
for line in sys.stdin:
    p.stdin.write(line)
    if line.startswith("run "):
        runs += 1
        if runs == {k}:
            p.stdin.write("bogus_command_from_the_test\n")
    p.stdin.flush()
p.stdin.close()
sys.exit(p.wait())
'''


def _assert_failed_run(r, out, cause):
    assert r.returncode == 1, r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l.startswith("drumdem run: error")]
    assert len(lines) == 1, r.stderr
    assert cause in lines[0] and str(out / "lammps" / "log.lammps") in lines[0], lines[0]
    assert "Traceback" not in r.stderr
    assert not (out / "run.json").exists()
    assert (out / "lammps" / "log.lammps").exists()


def test_lammps_error_mid_run_is_exit_1_with_the_log(tmp_path, runs):
    fake = tmp_path / "lmp"
    fake.write_text(FAKE_LMP.replace("{lmp}", LMP).replace("{k}", "12"))
    fake.chmod(0o755)
    out = tmp_path / "o"
    r = drumdem("run", runs["toml"], "--out", str(out), "--quiet", "--log-every", "0",
                env={"DRUMDEM_LMP": str(fake)}, timeout=300)
    _assert_failed_run(r, out, "ERROR: Unknown command: bogus_command_from_the_test")
    assert "bogus_command_from_the_test" in (out / "lammps" / "log.lammps").read_text()


def _children(pid):
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                ppid = int(stat.rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            if ppid == pid:
                out.append(int(d.name))
    return out


def _lmp_ranks(root):
    """The lmp processes under process ``root`` (drumdem → mpirun → lmp)."""
    found, todo = [], [root]
    while todo:
        p = todo.pop()
        for c in _children(p):
            try:
                exe = os.readlink(f"/proc/{c}/exe")
            except OSError:
                continue
            if os.path.basename(exe) == "lmp":
                found.append(c)
            todo.append(c)
    return found


@needs_mpi
def test_killed_rank_is_exit_1_with_the_log(tmp_path, runs):
    out = tmp_path / "o"
    cmd = [DRUMDEM, "run", runs["toml"], "--threads", "2", "--out", str(out), "--quiet", "--log-every", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and killed is None:
        ranks = _lmp_ranks(proc.pid)
        if len(ranks) == 2 and (out / "lammps" / "grains_000.data").exists():
            killed = max(ranks)
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.1)
    stdout, stderr = proc.communicate(timeout=120)
    assert killed, "the run ended before a rank could be killed"
    r = subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr)
    _assert_failed_run(r, out, "was killed by signal 9")


def test_kill9_and_resume_completes_the_lammps_run(tmp_path, runs):
    out = tmp_path / "killed"
    cmd = [DRUMDEM, "run", runs["toml"], "--out", str(out), "--quiet", "--log-every", "0",
           "--set", "output.checkpoint_interval=0.3"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert kill_at_checkpoint(proc, out, min_chunk=2, timeout=120), \
        "the run finished before a rotating-phase checkpoint could be killed"
    assert not (out / "run.json").exists()
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rec = json.loads((out / "run.json").read_text())
    assert rec["protocol"]["resumed"] >= 1 and rec["diagnostics"]["outside"] == 0
    assert rec["protocol"]["samples"] == json.loads((runs["native"] / "run.json").read_text())["protocol"]["samples"]
    log = (out / "lammps" / "log.lammps").read_text()
    assert log.count("pair_style granular") >= 2        # both segments in one log


# ------------------------------------------------------------------------------------
# against the native engine (slow)

def _check_crosscheck(res):
    from test_crosscheck import check_agreement

    check_agreement(res, "lammps")
    assert res["native"]["n"] == res["lammps"]["n"]


@pytest.mark.slow
def test_small_drum_profiles_agree_between_native_and_lammps():
    """R = 8 d, L = 3 d, Ω = 1.6 rad/s, 457 grains, the paper's law at s = 0.01 (about a
    minute: 10 s native, 45 s LAMMPS on a loaded machine)."""
    from drumdem.backends.lammps_crosscheck import crosscheck

    _check_crosscheck(crosscheck("quick", blocks=8))


@pytest.mark.slow
def test_bigger_drum_profiles_agree_between_native_and_lammps():
    """R = 10 d, L = 4 d, Ω = 0.8 rad/s, 952 grains, 1 + 2 rotations."""
    from drumdem.backends.lammps_crosscheck import crosscheck

    _check_crosscheck(crosscheck("slow", blocks=8))


# ------------------------------------------------------------------------------------
# the cluster path: deck here, job there, frames back into a run folder

def test_cluster_deck_runs_and_finishes_into_a_run_folder(tmp_path, runs):
    out = tmp_path / "cl"
    r = drumdem("lammps", "deck", runs["toml"], "--out", str(out), "--ranks", "8")
    assert r.returncode == 0, r.stderr
    here = out / "lammps-cluster"
    deck = (here / "in.rotate").read_text()
    meta = json.loads((here / "settle.json").read_text())
    k, frames = meta["schedule"]["steps_per_sample"], meta["schedule"]["frames"]
    assert "read_data settled.data add append" in deck and f"run {k * frames}" in deck
    assert "processors * 1 1" in deck and "limit_damping" in deck and f"reset_timestep {k}" in deck
    assert "mpirun -np 8 lmp" in (here / "submit.sh").read_text()
    # before the job: one line, exit 2, naming the missing frame
    r = drumdem("lammps", "finish", str(out))
    assert r.returncode == 2 and "missing" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (out / "run.json").exists()
    # the job (here, one rank), then finish
    r = drumdem("lammps", "finish", str(out), "--here", "1", timeout=600)
    assert r.returncode == 0, r.stderr
    rec = json.loads((out / "run.json").read_text())
    ref = json.loads((runs["native"] / "run.json").read_text())
    assert rec["protocol"]["samples"] == ref["protocol"]["samples"]
    assert rec["protocol"]["settle_time"] == pytest.approx(meta["checks"][-1]["time"] - meta["checks"][0]["time"],
                                                           abs=0.02)
    assert rec["engine"]["mode"].startswith("cluster deck") and rec["engine"]["lammps_version"]
    assert rec["diagnostics"]["outside"] == 0 and rec["diagnostics"]["n"] == ref["diagnostics"]["n"]
    for f in ("profile.csv", "surface_xz.csv", "flow.csv", "timeseries.csv", "side_view.png"):
        assert (out / f).exists(), f
    # the frames are the protocol's samples: the window's sample times
    ts = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1, usecols=0, ndmin=1)
    assert len(ts) == frames


def test_one_rank_listens_nowhere_and_ranks_hold_no_listener():
    """A serial lmp runs as an isolated singleton (no orted, nothing listening); with two
    ranks the lmp processes hold no listening socket (mpirun's own wiring is documented)."""
    sys.path.insert(0, str(ROOT / "tests" / "backends"))
    from _yade_sockets import listening_inodes_of

    from drumdem.backends.lammps import LammpsEngine

    cfg = tiny()
    for ranks in ((1, 2) if shutil.which("mpirun") else (1,)):
        with LammpsEngine(cfg, ranks) as e:
            e.fill(1)
            e.advance(0.01)
            root = e.pid
            procs = [root] + [c for c in _all_descendants(root)]
            names = {p: Path(f"/proc/{p}/comm").read_text().strip() for p in procs if Path(f"/proc/{p}").exists()}
            if ranks == 1:
                assert set(names.values()) == {"lmp"}, names        # no orted
                assert all(not listening_inodes_of(p) for p in names)
            else:
                lmps = [p for p, n in names.items() if n == "lmp"]
                assert len(lmps) == 2 and all(not listening_inodes_of(p) for p in lmps)


def _all_descendants(pid):
    out, todo = [], [pid]
    while todo:
        for c in _children(todo.pop()):
            out.append(c)
            todo.append(c)
    return out
