"""The stock-YADE backend (README, the stock-YADE backend): headless import with nothing listening, the
contact constants YADE makes from drumdem's config, restitution and sliding against the
native spring–slider and the physics, a tiny drum that builds, settles and rotates with every
grain inside, checkpoints, and the protocol's run folder."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from drumdem.backends import yade as Y
from drumdem.backends import yade_checks as C
from drumdem.config import G, RunConfig
from drumdem.errors import InputError

from _shared import PYTHON as PY, ROOT, kill_at_checkpoint

pytestmark = pytest.mark.skipif(not os.path.isdir(Y.YADE_PY), reason="stock YADE not installed")


# ------------------------------------------------------------------------------------
# nothing listens

from _yade_sockets import listening_inodes_of, yade_listeners  # noqa: E402


PROBE = r"""
import json, os, sys
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[2])
from _yade_sockets import listening_inodes_of
from drumdem.backends.yade import import_yade, YadeEngine
from drumdem.config import RunConfig
yade = import_yade(1)
after_import = sorted(listening_inodes_of())
e = YadeEngine(RunConfig({"drum": {"R_over_d": 4, "L_over_d": 2}, "time": {"stiffness": 0.01},
                          "contact": {"tangential": "spring_slider"}}), 1)
e.fill(1); e.advance(0.02)
print(json.dumps({"after_import": after_import, "after_run": sorted(listening_inodes_of()),
                  "remote_loaded": "yade.remote" in sys.modules, "threads": e.info()["threads"]}))
"""


def test_headless_import_opens_no_listening_socket():
    res = subprocess.run([PY, "-c", PROBE, str(ROOT / "python"), str(ROOT / "tests" / "backends")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["after_import"] == [] and out["after_run"] == []
    assert not out["remote_loaded"]            # yade.remote (the servers) never imported
    assert out["threads"] == 1
    # and nothing of ours (no YADE process, no child of this one) listens once it has exited
    assert yade_listeners() == set()


def test_the_socket_check_sees_our_own_listeners():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert any(p == port and pid == os.getpid() for p, pid, _ in yade_listeners())
    assert not any(p == port for p, _, _ in yade_listeners())


FOREIGN = r"""
import os, socket, sys, time
if os.fork():                 # the parent exits: the listener is re-parented, no child of the test
    os._exit(0)
s = socket.socket(); s.bind(("127.0.0.1", 0)); s.listen()
print(os.getpid(), s.getsockname()[1], flush=True)
time.sleep(120)
"""


def test_the_socket_check_ignores_listeners_the_test_did_not_start():
    """Another job's YADE session on this machine (its command line names yade) must not
    fail our tests: only processes this test run started count, even re-parented ones."""
    from _yade_sockets import TAG_VAR

    env = {k: v for k, v in os.environ.items() if k != TAG_VAR}     # not started by this run
    p = subprocess.Popen([PY, "-c", FOREIGN, "yade-foreign-session"], stdout=subprocess.PIPE, text=True, env=env)
    pid, port = map(int, p.stdout.readline().split())
    p.wait()
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            assert b"yade" in fh.read()                             # the old rule counted it
        assert not any(pp == port or ppid == pid for pp, ppid, _ in yade_listeners())
        # the same process started with this run's tag (inherited by default) is counted
        q = subprocess.Popen([PY, "-c", FOREIGN, "tagged"], stdout=subprocess.PIPE, text=True)
        qpid, qport = map(int, q.stdout.readline().split())
        q.wait()
        try:
            assert any(pp == qport and ppid == qpid for pp, ppid, _ in yade_listeners())
        finally:
            os.kill(qpid, 9)
    finally:
        os.kill(pid, 9)


def test_in_process_yade_leaves_no_listening_socket():
    Y.import_yade()
    assert listening_inodes_of() == set()
    assert "yade.remote" not in sys.modules


def test_import_keeps_stdout_and_dlopen_flags_clean():
    code = (f"import sys; sys.path.insert(0, {str(ROOT / 'python')!r}); f = sys.getdlopenflags();"
            "from drumdem.backends.yade import import_yade; import_yade(1);"
            "print('flags', f == sys.getdlopenflags())")
    res = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "flags True\n"        # YADE's banner went to stderr
    assert "Using python version" in res.stderr


# ------------------------------------------------------------------------------------
# constants

def test_combine_is_yades_rule():
    assert Y.combine(2.0, 2.0) == 1.0
    assert Y.combine(3.0, 6.0) == pytest.approx(2.0)
    assert Y.combine(0.0, 5.0) == 5.0 and Y.combine(0.0, 0.0) == 0.0


def test_material_values_give_every_contact_its_target():
    cfg = RunConfig({"time": {"stiffness": 0.01}, "walls": {"plates": {"kn": 2e4, "gamma_n": 0.3}}})
    for field in ("kn", "gamma_n", "kt"):
        mv = Y.material_values(cfg, field)
        for pair, (a, b) in {"dd": ("large", "large"), "ds": ("large", "small"), "ss": ("small", "small"),
                             "cylinder": ("large", "cylinder"), "plates": ("small", "plates")}.items():
            assert Y.combine(mv[a], mv[b]) == pytest.approx(cfg.contact(pair)[field], rel=1e-12)


def test_unrepresentable_constants_are_refused_naming_the_key():
    cfg = RunConfig({"contact": {"ds": {"kn": 1e4}}})
    with pytest.raises(InputError, match="contact.ds.kn"):
        Y.material_values(cfg, "kn")
    cfg = RunConfig({"walls": {"cylinder": {"kn": 9e4}}})   # stiffer than a grain can give
    with pytest.raises(InputError, match="walls.cylinder.kn"):
        Y.material_values(cfg, "kn")


def test_clip_false_and_the_paper_law_are_refused():
    with pytest.raises(InputError, match="contact.clip"):
        Y.YadeEngine(RunConfig({"contact": {"clip": False}}), 1)
    # no silent substitution: config.json, the hash and the folder would name another law
    with pytest.raises(InputError, match="contact.tangential.*spring_slider"):
        Y.YadeEngine(RunConfig({"drum": {"R_over_d": 4, "L_over_d": 2}}), 1)
    e = Y.YadeEngine(RunConfig({"drum": {"R_over_d": 4, "L_over_d": 2},
                                "contact": {"tangential": "spring_slider"}}), 1)
    assert not e.info()["law_substituted"] and e.info()["tangential_requested"] == "spring_slider"
    e.close()


def test_shell_flats_sit_at_R():
    Y.import_yade()
    R, L, N = 0.16, 0.04, Y.shell_segments(0.16, 0.008)
    assert N >= 128 and N % 4 == 0
    fs = Y.shell_facets(R, L, N)
    assert len(fs) == 2 * N
    for f in fs[:8]:
        v = np.array([list(f.state.pos + f.state.ori * w) for w in f.shape.vertices])
        assert np.allclose(np.hypot(v[:, 0], v[:, 1]), R / math.cos(math.pi / N), rtol=1e-12)
        mid = v[:, :2].mean(axis=0)                         # centroid of the triangle
        assert np.hypot(*mid) <= R / math.cos(math.pi / N)
        foot = (v[0, :2] + v[1, :2]) / 2    # vertices 0 and 1 are the flat's two edges
        assert np.hypot(*foot) == pytest.approx(R, rel=1e-12)
    z = np.array([[list(f.state.pos + f.state.ori * w)[2] for w in f.shape.vertices] for f in fs])
    assert z.min() == pytest.approx(0.0, abs=1e-15) and z.max() == pytest.approx(L, rel=1e-12)


# ------------------------------------------------------------------------------------
# restitution and sliding: YADE vs the native spring–slider vs the physics

@pytest.mark.parametrize("pair", C.YADE_PAIRS)
def test_restitution_agrees_with_native_and_the_contact_ode(pair):
    rec = C.check_pair(pair)
    phys = rec["yade_phys"]
    cfg = RunConfig({"contact": {"tangential": "spring_slider"}})
    target = cfg.contact({"dd": "dd", "ds": "ds", "ss": "ss"}.get(pair, "plates" if "wall" in pair else "cylinder"))
    # the contact YADE built has the per-contact constants of the config (factor-2 rule)
    assert phys["kn"] == pytest.approx(target["kn"], rel=1e-12)
    assert phys["cn"] == pytest.approx(target["gamma_n"], rel=1e-12)
    assert phys["ks"] == pytest.approx(target["kt"], rel=1e-12) and phys["cs"] == 0.0
    assert phys["tan_phi"] == pytest.approx(target["mu"], rel=1e-12)
    assert rec["yade_vs_native"] < C.TOL_AGREE_RESTITUTION     # measured: ~4e-7
    assert rec["yade_vs_expected"] < 5e-3 and rec["native_vs_expected"] < 5e-3
    assert rec["contact_time_yade"] == pytest.approx(rec["contact_time_native"], rel=1e-3)
    assert rec["pass"]


@pytest.mark.parametrize("wall", ["plate", "cylinder"])
def test_sliding_agrees_with_native_and_mu_g(wall):
    rec = C.check_slide(wall)
    assert rec["yade_vs_native"] < C.TOL_AGREE_SLIDE
    assert rec["yade_vs_expected"] < 1e-2 and rec["native_vs_expected"] < 1e-2
    assert rec["slip_min_yade"] > 0.1                    # it slid all along
    if wall == "cylinder":
        # between two corners of the turning polygon the floor falls away at R Ω²:
        # μ (g − R Ω²) minus the flat's tilt (see yade_slide)
        assert rec["yade_accel_between_corners"] == pytest.approx(rec["yade_expected_between_corners"], rel=1e-2)
    assert rec["pass"]


def test_frictionless_plate_does_not_drag_in_yade():
    res = C.yade_slide("plate", mu=0.0)
    assert abs(res["accel"]) < 1e-9


# ------------------------------------------------------------------------------------
# a tiny drum

def tiny(**kw):
    raw = {"drum": {"R_over_d": 6, "L_over_d": 3, "omega": 0.8}, "time": {"stiffness": 0.01},
           "contact": {"tangential": "spring_slider"}}
    for k, v in kw.items():
        raw.setdefault(k, {}).update(v)
    return RunConfig(raw)


def test_tiny_drum_builds_settles_and_rotates_with_every_grain_inside():
    cfg = tiny()
    e = Y.YadeEngine(cfg, 1)
    n = e.fill(cfg["run"]["seed"])
    assert n == e.n == cfg.grain_count()
    assert np.array_equal(np.sort(e.radii()), np.sort(np.where(e.kinds() == 0, cfg.d / 2, 0.4 * cfg.d)))
    assert np.allclose(e.masses(), np.where(e.kinds() == 0, *cfg.masses()), rtol=1e-12)
    m_d = cfg.masses()[0]
    for _ in range(100):
        e.advance(0.02)
        d = e.diagnostics()
        if d["kinetic_energy"] / e.n < 1e-4 * m_d * G * cfg.d:
            break
    else:
        pytest.fail("the YADE bed did not settle in 2 s")
    assert d["outside"] == 0 and d["contacts"] > e.n
    x_settled = e.positions()[:, 0].mean()
    e.set_omega(0.8)
    e.advance(0.6)
    d = e.diagnostics()
    p, v = e.positions(), e.velocities()
    assert d["outside"] == 0
    assert np.all(np.hypot(p[:, 0], p[:, 1]) < cfg.R) and np.all((p[:, 2] > 0) & (p[:, 2] < cfg.L))
    assert d["max_overlap_seen"] / cfg.d < 0.03
    # the drum drags the bed counter-clockwise: it moves up on the x > 0 side
    assert p[:, 0].mean() > x_settled + 0.01 * cfg.d
    omega_bed = np.mean((p[:, 0] * v[:, 1] - p[:, 1] * v[:, 0]) / np.maximum(p[:, 0]**2 + p[:, 1]**2, 1e-12))
    assert omega_bed > 0.2 * 0.8
    info = e.info()
    assert info["backend"] == "yade" and info["yade_version"] == "2023.02a" and not info["law_substituted"]
    e.close()


def test_insertion_is_the_native_engines():
    """Same kinds, radii and random positions as NativeEngine.fill (one batch: all fit)."""
    from drumdem.engine import NativeEngine

    cfg = tiny(drum={"fill": 0.2})
    nat = NativeEngine(cfg, 1)
    yad = Y.YadeEngine(cfg, 1)
    assert nat.fill(4) == yad.fill(4) == cfg.grain_count()
    assert yad.time == 0.0                     # one batch: nothing fell in between
    assert np.array_equal(nat.positions(), yad.positions())
    assert np.array_equal(nat.radii(), yad.radii()) and np.array_equal(nat.kinds(), yad.kinds())
    yad.close()


def test_contacts_in_the_drum_have_the_config_constants():
    cfg = tiny(walls={"plates": {"mu": 0.0}})
    e = Y.YadeEngine(cfg, 1)
    e.fill(1)
    e.advance(0.3)
    seen = {}
    with e._active() as O:
        for i in O.interactions:
            if not i.isReal:
                continue
            nw = e._n_walls
            if i.id1 < nw or i.id2 < nw:
                wall = min(i.id1, i.id2)
                kind = "plates" if wall in e._wall_ids[-2:] else "cylinder"
            else:
                k1, k2 = (int(e.kinds()[e._gids.index(j)]) for j in (i.id1, i.id2))
                kind = ("dd", "ds", "ss")[k1 + k2]
            seen.setdefault(kind, set()).add((round(i.phys.kn, 9), round(i.phys.cn, 12),
                                             round(i.phys.ks, 9), i.phys.cs,
                                             round(i.phys.tangensOfFrictionAngle, 12)))
    for kind, vals in seen.items():
        c = cfg.contact(kind)
        assert vals == {(round(c["kn"], 9), round(c["gamma_n"], 12), round(c["kt"], 9), 0.0,
                         round(c["mu"], 12))}, kind
    assert {"dd", "ds", "ss", "cylinder", "plates"} <= set(seen)
    assert cfg.contact("plates")["mu"] == 0.0
    e.close()


def test_periodic_drum_keeps_every_grain_inside():
    cfg = tiny(drum={"periodic": True})
    e = Y.YadeEngine(cfg, 1)
    e.fill(2)
    e.advance(0.4)
    e.set_omega(0.8)
    e.advance(0.3)
    d = e.diagnostics()
    p = e.positions()
    assert d["outside"] == 0 and np.all((p[:, 2] >= 0) & (p[:, 2] < cfg.L))
    assert d["kinetic_energy"] / e.n < 1e-2 * cfg.masses()[0] * G * cfg.d   # no grain in free fall
    assert e.info()["periodic"]
    e.close()


def test_checkpoint_continues_to_the_last_bit_of_rounding():
    """YADE's own serialization (O.sceneToString) restores the scene, shear histories
    included; the continuation matches to rounding (~1e-16 m), not bit for bit (see
    results/yade/README.md)."""
    cfg = tiny()
    e = Y.YadeEngine(cfg, 1)
    e.fill(1)
    e.advance(0.2)
    e.set_omega(0.8)
    e.advance(0.05)
    st = e.state()
    assert all(isinstance(v, np.ndarray) for v in st.values())
    e.advance(0.03)
    pa, ta = e.positions(), e.time
    f = Y.YadeEngine(cfg, 1)
    f.restore(st)
    assert f.n == e.n and f.omega == 0.8 and np.array_equal(f.kinds(), e.kinds())
    f.advance(0.03)
    assert f.time == ta
    assert np.abs(f.positions() - pa).max() < 1e-12 * cfg.d / 0.008
    e.close()
    f.close()


def test_killed_yade_run_resumes_from_its_checkpoint(tmp_path):
    """kill -9 during a YADE run, then --resume: the run completes from the checkpoint
    (statistically the same run; YADE restores to rounding, not bit for bit)."""
    path = tmp_path / "tiny.toml"
    path.write_text("[run]\nname = \"yade-resume\"\n[drum]\nR_over_d = 6\nL_over_d = 3\nomega = 2.0\n"
                    "[time]\nstiffness = 0.01\ndt_divisor = 25\n[contact]\ntangential = \"spring_slider\"\n"
                    "[protocol]\ntransient_rotations = 0.1\nwindow_rotations = 0.3\nsamples_per_rotation = 100\n"
                    "[output]\nsnapshots = 0\npictures = false\ncheckpoint_interval = 0.2\n")
    out = tmp_path / "run"
    cmd = [PY, str(ROOT / "drumdem"), "run", str(path), "--backend", "yade", "--out", str(out),
           "--threads", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if not kill_at_checkpoint(proc, out, timeout=600, poll=0.1):
        pytest.skip("the run finished before it could be killed")
    assert not (out / "run.json").exists()
    res = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    rec = json.loads((out / "run.json").read_text())
    assert rec["protocol"]["resumed"] == 1 and rec["protocol"]["samples"] == 30
    assert rec["engine"]["backend"] == "yade" and rec["diagnostics"]["outside"] == 0


def test_two_engines_in_one_process_do_not_disturb_each_other():
    a = Y.YadeEngine(tiny(), 1)
    a.fill(1)
    a.advance(0.05)
    pa = a.positions()
    b = Y.YadeEngine(tiny(drum={"R_over_d": 5}), 1)
    b.fill(2)
    b.advance(0.05)
    assert np.array_equal(a.positions(), pa) and a.n != b.n
    a.close()
    b.close()


def test_protocol_writes_the_run_folder_with_the_yade_backend(tmp_path):
    """./drumdem run --backend yade on a very short run: the same outputs as native."""
    raw = ("[run]\nname = \"yade-tiny\"\n[drum]\nR_over_d = 6\nL_over_d = 3\nomega = 2.0\n"
           "[time]\nstiffness = 0.01\ndt_divisor = 25\n[contact]\ntangential = \"spring_slider\"\n"
           "[protocol]\ntransient_rotations = 0.05\nwindow_rotations = 0.1\nsamples_per_rotation = 100\n"
           "[output]\nsnapshots = 1\npictures = false\n")
    path = tmp_path / "tiny.toml"
    path.write_text(raw)
    out = tmp_path / "run"
    res = subprocess.run([PY, str(ROOT / "drumdem"), "run", str(path), "--backend", "yade", "--out", str(out),
                          "--threads", "1", "--quiet"], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    rec = json.loads((out / "run.json").read_text())
    assert rec["engine"]["backend"] == "yade" and rec["config"]["run"]["backend"] == "yade"
    assert rec["diagnostics"]["outside"] == 0 and rec["protocol"]["samples"] == 10
    for f in ("profile.csv", "surface_xz.csv", "flow.csv", "config.json", "snapshots.pvd"):
        assert (out / f).exists(), f
    assert yade_listeners() == set()
