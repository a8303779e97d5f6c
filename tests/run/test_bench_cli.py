"""./drumdem bench: the case flags (--case, --R, --L, --omega, --n, --copies) — what they
refuse (exit 2, one line naming the flag, the value and the rule) and what --dry-run says
before anything is prepared. Fast: nothing is simulated (the stacked copies on 300 grains)."""

import numpy as np
import pytest

from drumdem import bench

from _shared import one_line_error, run_cli


def drumdem(*args):
    return run_cli(*args, timeout=120)


@pytest.mark.parametrize("args,needles", [
    (("--R", "1"), ("--R = 1.0", "(2, 1e4]", "drum.R_over_d", "grain diameters")),
    (("--R", "nan"), ("--R", "finite")),
    (("--L", "0.5"), ("--L = 0.5", "(1, 1e5]", "drum.L_over_d")),
    (("--omega", "0"), ("--omega = 0.0", "> 0 rad/s", "turning")),
    (("--omega", "200"), ("--omega = 200.0", "[0, 100]")),
    (("--n", "20000", "--L", "5"), ("--n = 20000", "--L 5", "give one")),
    (("--case", "paper40", "--n", "1000"), ("--n = 1000", "R = 40 d", "must be >")),
    (("--copies", "1,x"), ("--copies", "integers")),
    (("--copies", "0"), ("--copies", "[1, 1024]")),
    (("--repeat", "0"), ("--repeat = 0", "[1, 100]")),
    (("--case", "paper40", "--backend", "yade"), ("--backend = 'yade'", "--backend native")),
    (("--R", "1500", "--L", "20"), ("--R, --L", "memory")),
    (("--R", "1500", "--L", "10000"), ("--R, --L", "measure.bin_width_d")),
    (("--copies", "1,1000", "--case", "paper40"), ("--copies", "memory")),
])
def test_bad_flags_are_one_line(args, needles):
    one_line_error(drumdem("bench", *args, "--dry-run"), *needles)


def test_dry_run_says_the_case_and_the_preparation(tmp_path, monkeypatch, capsys):
    from drumdem import cli

    monkeypatch.setattr(bench, "CACHE", tmp_path)     # nothing prepared
    monkeypatch.setattr(bench, "prepared_state", lambda *a, **k: pytest.fail("a dry run prepares nothing"))
    assert cli.main(["bench", "--case", "paper40", "--copies", "1,8", "--dry-run"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 3
    n = bench.CASES["paper40"].config().grain_count()
    assert "paper40 R=40d, L=10d, Ω=0.2, s=0.1, dt=6.48e-06" in out[0] and f"N = {n}" in out[0]
    assert "to prepare: about" in out[0] and "min" in out[0]
    assert f"copies 8: N = {8 * n}, L = 80 d" in out[2]
    # --R/--L/--omega: that drum, the paper's stiffness, no length series unless asked
    assert cli.main(["bench", "--R", "30", "--L", "6", "--omega", "0.3", "--dry-run"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "R=30d, L=6d, Ω=0.3, s=1, dt=5e-06" in out[0]
    # --n says the length it sets (stderr), never silently
    assert cli.main(["bench", "--case", "paper40", "--n", "20000", "--dry-run"]) == 0
    cap = capsys.readouterr()
    L = bench.CASES["paper40"].config(n_target=20000)["drum"]["L_over_d"]
    assert f"L = {L:.3g} d" in cap.err and "--n 20000" in cap.err and f"L={L:.3g}d" in cap.out


def test_cases_and_the_cache_key():
    # the default case keeps the cache key it always had (prepared states stay valid)
    assert bench.cache_path(10.0) == bench.cache_path(case=bench.CASES["bench"])
    assert bench.cache_path(10.0) != bench.cache_path(case=bench.CASES["paper40"])
    p40 = bench.CASES["paper40"].config()
    assert (p40["drum"]["R_over_d"], p40["drum"]["L_over_d"], p40["drum"]["omega"], p40["time"]["stiffness"]) == \
        (40.0, 10.0, 0.2, 0.1)
    assert bench.CASES["paper40"].run_dt() == pytest.approx(6.48e-6, rel=1e-3)
    # the first rotation turns the same angle at every Ω
    assert bench.spin_soft(bench.CASES["paper40"]) == pytest.approx(2 * bench.SPIN_SOFT)
    a = bench.preparation_estimate(case=bench.CASES["bench"])
    b = bench.preparation_estimate(case=bench.CASES["paper40"])
    assert b["n"] == p40.grain_count() and b["seconds"] > 3 * a["seconds"]


def test_stacked_copies():
    cfg = bench.case_config(3.0, 0.01, R_over_d=8.0, omega=1.0)
    from drumdem.engine import NativeEngine

    eng = NativeEngine(cfg, threads=1)
    n = eng.fill(3)
    eng.step(50)
    big_cfg, st = bench.stacked(cfg, eng.state(), 3)
    assert big_cfg["drum"]["L_over_d"] == 9.0 and big_cfg["drum"]["R_over_d"] == 8.0
    big = NativeEngine(big_cfg, threads=1)
    big.restore(st)
    pos = big.positions()
    assert big.n == 3 * n
    p0, v0, w0 = eng.positions(), eng.velocities(), eng.sim.angular_velocities()
    # copy 0 and 2 translated, copy 1 mirrored about z = 1.5 L (v_z and ω_x, ω_y reversed)
    np.testing.assert_allclose(pos[2 * n:] - [0, 0, 2 * cfg.L], p0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(pos[n:2 * n] * [1, 1, -1] + [0, 0, 2 * cfg.L], p0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(big.velocities()[n:2 * n], v0 * [1, 1, -1])
    np.testing.assert_array_equal(big.sim.angular_velocities()[n:2 * n], w0 * [-1, -1, 1])
    np.testing.assert_array_equal(big.velocities()[2 * n:], v0)
    big.step(5)
    assert big.health()["non_finite"] == 0 and big.health()["outside"] == 0


def test_bench_from_a_run_times_its_own_checkpointed_state(tmp_path, inflight_run):
    """--from RUN_FOLDER: the run's drum, stiffness, dt and grain order, from its checkpoint
    (a killed tiny run here); refused in one line with the case flags or without a checkpoint."""
    import json
    import shutil

    out = inflight_run
    r = drumdem("bench", "--from", out, "--steps", "20", "--threads", "1", "--json")
    assert r.returncode == 0, r.stderr
    (run,) = json.loads(r.stdout)["runs"]
    cfg = json.loads((out / "config.json").read_text())["derived"]
    assert run["case"] == "from_run" and run["n"] == cfg["N"] and run["dt"] == pytest.approx(cfg["dt"])
    assert run["stiffness"] == 0.01 and run["particle_steps_per_s"] > 0 and run["rotations_per_hour"] > 0
    before = (out / "checkpoint.npz").read_bytes()
    dry = drumdem("bench", "--from", out, "--dry-run")
    assert dry.returncode == 0 and f"N = {cfg['N']}" in dry.stdout and "its own grain order" in dry.stdout
    assert (out / "checkpoint.npz").read_bytes() == before            # the run is not touched
    one_line_error(drumdem("bench", "--from", out, "--case", "paper40"), "--from", "not with --case")
    one_line_error(drumdem("bench", "--from", tmp_path), "--from", "no config.json")
    bare = tmp_path / "bare"
    shutil.copytree(out, bare)
    (bare / "checkpoint.npz").unlink()
    one_line_error(drumdem("bench", "--from", bare), "--from", "no checkpoint.npz")
