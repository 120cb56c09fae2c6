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
