"""The `jaxmorph` command, end to end (in-process and in fresh processes, small budgets).

Every test runs with ``XDG_CACHE_HOME`` in a temporary directory (and ``JAXMORPH_CACHE_DIR``
unset), so the compilation cache the command turns on by default never touches the real home.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import cache, cli

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def xdg(tmp_path, monkeypatch):
    """A temporary ``XDG_CACHE_HOME``: the CLI's default cache is ``xdg / "jaxmorph"``."""
    home = tmp_path / "xdg"
    monkeypatch.setenv("XDG_CACHE_HOME", str(home))
    monkeypatch.delenv("JAXMORPH_CACHE_DIR", raising=False)
    before = jax.config.jax_compilation_cache_dir
    yield home
    assert jax.config.jax_compilation_cache_dir == before  # main() left JAX's cache as it found it


def listing(root: Path):
    """``(entries, bytes, names)`` of a cache directory, from the file system alone (the bytes
    and names include the stored programs in ``programs/``)."""
    files = [p for p in root.iterdir() if p.is_file()] if root.is_dir() else []
    files += programs(root) + programs(root, "optima")
    return (sum(p.name.endswith("-cache") for p in files), sum(p.stat().st_size for p in files),
            sorted(p.name for p in files))


def programs(root: Path, folder: str = "programs") -> list[Path]:
    d = root / folder
    return sorted(p for p in d.iterdir() if p.is_file()) if d.is_dir() else []


def run_cli(*args, env_home: Path):
    """``python -m jaxmorph.cli ARGS`` in a fresh process on this worktree, with its own XDG home."""
    env = {k: v for k, v in os.environ.items() if k != "JAXMORPH_CACHE_DIR"}
    env.update(XDG_CACHE_HOME=str(env_home), PYTHONPATH=os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "jaxmorph.cli", *args], capture_output=True, text=True,
                       timeout=300, env=env, cwd=REPO)
    assert p.returncode == 0, p.stderr[-2000:]
    return p.stdout


def test_optimize_prints_designs_beside_the_optimum_and_the_gap(capsys):
    assert cli.main(["optimize", "--method", "cmaes", "--problem", "ellipse", "--seeds", "1", "2"]) == 0
    out = capsys.readouterr().out
    opt = float(re.search(r"true optimum .* reward=([0-9.]+)", out).group(1))
    rows = [ln.split() for ln in out.splitlines() if re.match(r"^\s+[12]\s", ln)]
    assert len(rows) == 2
    for row in rows:
        l1, l2, best, gap = map(float, row[1:5])
        assert l1 >= l2  # canonical designs
        assert gap == pytest.approx(opt - best, abs=2e-6)
        assert gap < 1e-4  # CMA-ES at the paper budget is close to the optimum
        assert gap > -1e-9  # float64 gaps: never above the float64 optimum beyond its accuracy
        # the printed BEST is the float64 reward of the printed (canonical) design
        assert best == pytest.approx(float(jm.reward(np.array([l1, l2, 1.0]), jm.Ellipse(0.40, 0.25))), abs=2e-5)
    assert "jax " in out


def test_a_design_above_the_ground_truth_becomes_the_reference_with_a_note(monkeypatch, capsys):
    # a ground truth 1e-3 below the true optimum (as a grid search that missed a narrow peak would
    # give): CMA-ES's designs beat it, so the gaps are to the best of them, none negative
    true_gt, how = cli._timed_optimum(jm.problems.paper("ellipse"))
    low = true_gt._replace(reward=true_gt.reward - 1e-3)
    monkeypatch.setattr(cli, "_timed_optimum", lambda problem: (low, how))
    assert cli.main(["optimize", "--method", "cmaes", "--problem", "ellipse", "--seeds", "1", "2"]) == 0
    out = capsys.readouterr().out
    rows = [list(map(float, ln.split()[3:7])) for ln in out.splitlines() if re.match(r"^\s+[12]\s", ln)]
    assert len(rows) == 2
    scores = [v for best, _, greedy, _ in rows for v in (best, greedy)]
    reference = max(scores)
    assert reference > low.reward
    for best, gap, greedy, ggap in rows:
        # printed to 6 decimals (rewards) and 3 digits (gaps)
        assert gap == pytest.approx(reference - best, rel=1e-2, abs=1.1e-6)
        assert ggap == pytest.approx(reference - greedy, rel=1e-2, abs=1.1e-6)
        assert gap >= 0 and ggap >= 0
    assert min(min(r[1], r[3]) for r in rows) == 0.0
    note = re.search(r"a returned design scores ([0-9.e+-]+) above the ground truth", out)
    assert note is not None and float(note.group(1)) == pytest.approx(reference - low.reward, rel=0.06)


def test_bad_flags_exit_2_with_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["optimize", "--method", "nope"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown method 'nope'" in err[0] and "cmaes" in err[0]
    with pytest.raises(SystemExit) as exc:
        cli.main(["optimize", "--budget", "0"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        cli.main(["optimize", "--seeds", "x"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        cli.main(["frobnicate"])
    assert exc.value.code == 2


def test_methods_lists_the_registry(capsys):
    assert cli.main(["methods"]) == 0
    names = capsys.readouterr().out.split()
    assert {"cmaes", "pso", "random"} <= set(names)


def seed_rows(out: str) -> list[str]:
    return [ln for ln in out.splitlines() if re.match(r"^\s+[12]\s", ln)]


def test_the_cache_is_on_by_default_and_a_second_process_loads_from_it(xdg):
    cmd = ("optimize", "--method", "random", "--budget", "64", "--seeds", "1", "2")
    first = run_cli(*cmd, env_home=xdg)
    root = xdg / "jaxmorph"
    n, size, names = listing(root)
    k = len(programs(root))
    assert n >= 1 and k == 2  # the run's and the float64 re-scoring's traced programs
    assert first.splitlines()[-1] == (f"compilation cache {root}: {cli._count(n, 'entry', 'entries')}, 2 programs, "
                                      f"0 optima, {size} bytes ({size / 2**20:.1f} MiB)")  # the paper's: shipped
    second = run_cli(*cmd, env_home=xdg)
    assert listing(root)[2] == names  # the same programs: loaded, nothing written
    assert len(seed_rows(first)) == 2 and seed_rows(second) == seed_rows(first)


def test_no_cache_turns_it_off_and_cache_dir_chooses_the_directory(xdg, tmp_path, capsys):
    cmd = ["optimize", "--method", "random", "--budget", "64", "--seeds", "1"]
    assert cli.main([*cmd, "--no-cache"]) == 0
    assert not (xdg / "jaxmorph").exists()
    assert "compilation cache" not in capsys.readouterr().out
    mine = tmp_path / "mine"
    assert cli.main([*cmd, "--cache", str(mine)]) == 0
    assert mine.is_dir() and not (xdg / "jaxmorph").exists()
    assert capsys.readouterr().out.splitlines()[-1].startswith(f"compilation cache {mine}: ")
    with pytest.raises(SystemExit) as exc:
        cli.main([*cmd, "--cache", str(mine), "--no-cache"])
    assert exc.value.code == 2
    assert "--no-cache" in capsys.readouterr().err


def test_cache_info_and_clear(xdg, capsys):
    root = xdg / "jaxmorph"
    assert cli.main(["cache", "info"]) == 0
    assert capsys.readouterr().out.splitlines() == [f"location: {root}", "entries:  0", "programs: 0", "optima:   0",
                                                    "size:     0 bytes (0.0 MiB)"]
    before = {k: getattr(jax.config, k) for k in cli._JAX_CACHE_OPTIONS}
    jm.enable_cache(root)  # fill it as a run would
    try:
        jax.jit(lambda x: x * 11 + 2)(jax.numpy.ones(4)).block_until_ready()
        cache.stored_call("test-cli", jax.jit(lambda p, a: p(a)), None,
                          (jm.problems.paper("ellipse"), jax.numpy.zeros(3)))
    finally:
        jm.disable_cache()
        for k, v in before.items():
            jax.config.update(k, v)
    (root / "keep.txt").write_text("mine")  # not an entry: clear leaves it
    n, size, _ = listing(root)
    size -= len("mine")
    assert n >= 1 and len(programs(root)) == 1
    assert cli.main(["cache", "info"]) == 0
    assert capsys.readouterr().out.splitlines() == [
        f"location: {root}", f"entries:  {n}", "programs: 1", "optima:   0",
        f"size:     {size} bytes ({size / 2**20:.1f} MiB)"]
    assert cli.main(["cache", "clear"]) == 0
    assert capsys.readouterr().out.strip() == (f"removed {cli._count(n, 'entry', 'entries')}, 1 program and 0 optima "
                                               f"({size} bytes ({size / 2**20:.1f} MiB)) from {root}")
    assert listing(root)[2] == ["keep.txt"]
    (root / "keep.txt").unlink()
    assert cli.main(["cache", "clear", "--dir", str(root)]) == 0
    assert not root.exists()


def test_cache_flag_on_a_file_exits_2_naming_it(tmp_path, capsys):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    for argv in (["optimize", "--method", "random", "--cache", str(blocker)], ["cache", "info", "--dir", str(blocker)]):
        with pytest.raises(SystemExit) as exc:
            cli.main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and ("--cache" in err[0] or "--dir" in err[0]) and "not_a_dir" in err[0]


def band_match_reward(name: str, x64: bool) -> float:
    """The band-match baseline's reward from its closed form: the path's radial band [b, a] by
    hand (centred ellipse: its semi-axes; centred rectangle: half its short side and half its
    diagonal), L1 = (a + b) / 2, L2 = (a - b) / 2, scored by jm.reward in float64 or float32."""
    b, a = {"ellipse": (0.25, 0.40), "rectangle": (0.20, float(np.hypot(0.70, 0.40) / 2))}[name]
    p = jm.problems.paper(name)
    with jax.enable_x64(x64):
        dtype = np.float64 if x64 else np.float32
        d = jax.numpy.asarray(np.array([(a + b) / 2, (a - b) / 2, np.pi / 2]), dtype)
        r = jm.reward(d, p.task, kind=p.kind, n_points=p.n_points, weights=p.weights)
        assert r.dtype == dtype
        return float(r)


def test_ground_truth_x64_computes_the_baselines_in_float64(capsys):
    for flags, x64 in (([], False), (["--x64"], True)):
        assert cli.main(["ground-truth", *flags]) == 0
        rows = {ln.split()[0]: ln.split()[1:] for ln in capsys.readouterr().out.splitlines()[1:]}
        for name in ("ellipse", "rectangle"):
            assert rows[name][-1] == f"{band_match_reward(name, x64):.6f}", (name, flags)
    # the rectangle's band-match is where float32 and float64 differ in the printed digits
    assert f"{band_match_reward('rectangle', True):.6f}" != f"{band_match_reward('rectangle', False):.6f}"


def test_an_unusable_default_location_warns_and_runs_without_the_cache(monkeypatch, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # $XDG_CACHE_HOME/jaxmorph cannot be made
    assert cli.main(["optimize", "--method", "random", "--budget", "64", "--seeds", "1"]) == 0
    cap = capsys.readouterr()
    assert "running without the compilation cache" in cap.err and "a_file" in cap.err
    assert len(seed_rows(cap.out)) == 1 and "compilation cache" not in cap.out


def test_seeds_do_not_wrap_and_bad_seeds_and_budgets_exit_2(capsys):
    assert cli.main(["optimize", "--method", "random", "--problem", "ellipse", "--no-cache",
                     "--seeds", "0", str(2**32), "--budget", "64"]) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines() if re.match(r"^\s*(0|4294967296)\s", ln)]
    assert len(rows) == 2 and rows[0][1:] != rows[1][1:]  # two seeds, two runs
    for args, words in [
        (["--seeds", "-1"], "seeds must lie in [0, 2**64 - 1]"),
        (["--seeds", "3", "3"], "seeds must be distinct"),
        (["--budget", str(10**18)], f"budget={10**18} is too large"),
        (["--budget", str(10**30)], f"budget={10**30} is too large"),
        (["--preset", "paper"], "no presets for method 'random'"),
    ]:
        with pytest.raises(SystemExit) as exc:
            cli.main(["optimize", "--method", "random", "--problem", "ellipse", "--no-cache", *args])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err



def test_optimize_compiles_each_program_once_and_a_second_run_compiles_nothing(capsys):
    compiled = []

    def listen(event, duration, fun_name=None, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiled.append(fun_name)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        argv = ["optimize", "--method", "pso", "--problem", "rectangle", "--seeds", "3", "4", "--budget", "95",
                "--no-cache"]
        assert cli.main(argv) == 0
        first = list(compiled)
        assert cli.main(argv) == 0
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    # the method's program once, and the float64 re-scoring at most once (the best and the greedy
    # actions share one program, which another test in this process may already have compiled:
    # two rectangle designs); besides them only JAX's staging of host arrays (keys, actions)
    assert first.count("jit(_solve_seeds)") == 1 and first.count("jit(_score)") <= 1
    assert set(first) <= {"jit(_solve_seeds)", "jit(_score)", "jit(stage)"}
    assert compiled == first  # the second run: every program from jit's cache
    capsys.readouterr()


@pytest.mark.parametrize("unbuffered", ["", "1"])
def test_a_reader_that_goes_away_ends_the_command_quietly(unbuffered):
    """``jaxmorph ... | head -1``: the pipe's reader is gone before the command writes (stdout
    buffered, as usual, or not): exit 1, nothing on stderr, no traceback."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env.update(PYTHONPATH=os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]))
    if unbuffered:
        env["PYTHONUNBUFFERED"] = unbuffered
    r, w = os.pipe()
    os.close(r)
    try:
        p = subprocess.run([sys.executable, "-m", "jaxmorph.cli", "methods"], stdout=w, stderr=subprocess.PIPE,
                           text=True, env=env, timeout=120)
    finally:
        os.close(w)
    assert (p.returncode, p.stderr) == (1, "")


def test_the_command_ends_at_once_with_its_exit_code_and_all_its_output(tmp_path):
    """``python -m jaxmorph.cli`` (what the ``jaxmorph`` script runs): :func:`cli.console_main`
    leaves with ``os._exit`` once the command is done, after every line is written."""
    env = {k: v for k, v in os.environ.items() if k != "JAXMORPH_CACHE_DIR"}
    env.update(XDG_CACHE_HOME=str(tmp_path), PYTHONPATH=os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]))

    def run(*args):
        return subprocess.run([sys.executable, "-m", "jaxmorph.cli", *args], capture_output=True, text=True,
                              timeout=300, env=env, cwd=REPO)

    ok = run("optimize", "--method", "random", "--seeds", "1", "2", "--budget", "64")
    assert ok.returncode == 0, ok.stderr[-2000:]
    lines = ok.stdout.splitlines()
    assert [ln.split()[0] for ln in lines if re.match(r"^\s+[12]\s", ln)] == ["1", "2"]
    # the footer, the last lines written; the executables it counts are on disk
    assert lines[-2].startswith("jax ") and lines[-1].startswith("compilation cache ")
    entries = int(re.search(r": (\d+) entr", lines[-1]).group(1))
    on_disk = [p for p in (tmp_path / "jaxmorph").iterdir() if p.name.endswith("-cache")]
    assert entries >= 1 and len(on_disk) == entries
    bad = run("optimize", "--budget", "0")
    assert (bad.returncode, bad.stdout) == (2, "")
    assert "--budget must be >= 1, got 0" in bad.stderr
