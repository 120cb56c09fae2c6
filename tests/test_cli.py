"""The `jaxmorph` command, end to end (in-process, small budgets)."""

import re

import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import cli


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


def test_cache_flag_a_second_run_loads_the_program_and_prints_the_same_designs(tmp_path):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "jaxmorph.cli", "optimize", "--method", "random", "--budget", "64",
           "--seeds", "1", "2", "--cache", str(tmp_path)]
    runs = [subprocess.run(cmd, capture_output=True, text=True, timeout=300) for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr[-2000:]
    designs = [[ln for ln in r.stdout.splitlines() if re.match(r"^\s+[12]\s", ln)] for r in runs]
    assert len(designs[0]) == 2 and designs[0] == designs[1]
    assert "0 loaded, 1 written" in runs[0].stdout.splitlines()[-1]
    assert "1 loaded, 0 written" in runs[1].stdout.splitlines()[-1]
    assert any((tmp_path / "xla").iterdir())


def test_cache_flag_on_a_file_exits_2_naming_it(tmp_path, capsys):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    with pytest.raises(SystemExit) as exc:
        cli.main(["optimize", "--method", "random", "--cache", str(blocker)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cache" in err[0] and "not_a_dir" in err[0]
    assert jm.cache_info()["dir"] is None
