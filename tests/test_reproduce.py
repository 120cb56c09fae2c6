"""`jaxmorph reproduce`, end to end: the quick protocol runs once per session (the CLI, in process,
with conftest.py's ``QUICK_METHODS``) and every file it writes is checked against numbers computed
here, from the per-seed CSVs, from the paper's closed-form baselines and from ``jm.reward`` itself.

The quick run is conftest.py's session fixture ``quick_reproduce`` (``test_notebooks.py`` shows the
same output directory in the reproduction notebook instead of running the protocol again).
"""

from __future__ import annotations

import csv
import errno
import math
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.image
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import cli
from jaxmorph import experiments as ex
from jaxmorph import report

ROOT = Path(__file__).resolve().parents[1]

NAMES = {"SAC": "sac", "DDPG": "ddpg", "PPO": "ppo", "Grid": "grid", "PSO": "pso", "BO": "bo",
         "CMA-ES": "cmaes", "Gradient": "gradient"}
#: Evaluations per seed, by hand: 512-episode budget (PPO: 4 rollouts of 128; CMA-ES: 42
#: generations of 12; PSO: 30 initial + 16 x 30) and, on the circle, the paper's budgets.
_EVALS = {
    "circle": {"sac": 512, "ddpg": 512, "ppo": 512, "grid": 2025, "pso": 3630, "bo": 45, "cmaes": 720,
               "gradient": 60},
    "ellipse": {"sac": 512, "ddpg": 512, "ppo": 512, "cmaes": 504, "pso": 510, "gradient": 512},
}
_EVALS["rectangle"] = _EVALS["ellipse"]
CIRCLE_ORDER = ["SAC", "DDPG", "PPO", "Grid", "PSO", "BO", "CMA-ES", "Gradient"]  # the paper's tables
SHAPE_ORDER = ["SAC", "DDPG", "PPO", "CMA-ES", "PSO", "Gradient"]


def evals(protocol) -> dict[str, dict[str, int]]:
    """Evaluations per seed of each run of ``protocol`` (the quick one, or a subset of its methods)."""
    return {t: {m: _EVALS[t][m] for m in protocol.methods(t)} for t in protocol.tasks}


FIGURES = ["training_curves_circle.png", "training_curves_ellipse.png", "training_curves_rectangle.png",
           "annulus_ellipse.png", "annulus_rectangle.png", "morphology_ellipse.png",
           "morphology_rectangle.png", "circle_endpoints.png", "circle_abs_error.png",
           "arm_circle.png", "arm_ellipse.png", "arm_rectangle.png"]

@pytest.fixture(autouse=True)
def _temporary_cache_home(tmp_path, monkeypatch):
    """The CLI's default compilation cache in a temporary directory for every test here."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv("JAXMORPH_CACHE_DIR", raising=False)


@pytest.fixture(scope="session")
def quick(quick_reproduce):
    return quick_reproduce


def read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], [dict(zip(rows[0], r)) for r in rows[1:]]


def per_seed(out: Path, task: str, method: str) -> dict[str, np.ndarray]:
    cols, rows = read_csv(out / f"{task}_{method}_per_seed.csv")
    return {c: np.array([float(r[c]) for r in rows]) for c in cols}


def canonical(l1, l2):
    return np.maximum(l1, l2), np.minimum(l1, l2)


# ----------------------------------------------------------------------------------------------
# the run and its files


def test_quick_run_exits_0_with_progress_and_its_wall_time(quick):
    assert quick["rc"] == 0
    n_runs = len(ex.plan(quick["protocol"]))
    lines = quick["stdout"].splitlines()
    assert sum(ln.startswith("[ground truth]") for ln in lines) == 3
    done = [int(m.group(1)) for ln in lines if (m := re.match(rf"\[\s*(\d+)/{n_runs}\] ", ln))]
    assert done == list(range(1, n_runs + 1))  # one progress line per run, in order
    wall = float(re.search(r"wall time ([0-9.]+) s for the quick protocol", quick["stdout"]).group(1))
    # the printed wall time is the run's own (tests assert no timing targets: README measures them)
    assert 0 < wall <= quick["seconds"]


def test_quick_run_says_on_stderr_which_job_starts_and_how_many_there_are(quick):
    started = [ln for ln in quick["stderr"].splitlines() if re.match(r"^\[\d+/\d+\] ", ln)]
    todo = ex.plan(quick["protocol"])
    n_runs = len(todo)
    assert len(ex.plan(ex.quick())) == 20 and [p for p in ex.plan(ex.quick()) if p in todo] == todo
    assert started == [f"[{i}/{n_runs}] {p.method} on {p.task} (2 seeds)" for i, p in enumerate(todo, 1)]


def test_every_file_is_written_and_nothing_half_written(quick):
    out = quick["out"]
    names = {p.name for p in out.iterdir()}
    expected = {f"{t}_{m}_per_seed.csv" for t, e in evals(quick["protocol"]).items() for m in e}
    expected |= {"circle_summary_methods.csv", "combined_ellipse_hybrid_algos_L1L2R.csv",
                 "combined_rectangle_hybrid_algos_L1L2R.csv", "ground_truth.csv", "summary.md"}
    expected |= set(FIGURES)
    assert expected <= names
    assert not [n for n in names if n.startswith(".") or n.endswith(".tmp")]  # no temporary files
    umask = os.umask(0o022)
    os.umask(umask)
    for n in names:
        assert (out / n).stat().st_mode & 0o777 == 0o666 & ~umask  # the usual mode
    for n in FIGURES:
        img = matplotlib.image.imread(out / n)
        assert img.ndim == 3 and min(img.shape[:2]) >= 300


def test_per_seed_csvs_have_the_columns_evaluations_and_rewards_of_their_designs(quick, x64):
    out = quick["out"]
    for task, e in evals(quick["protocol"]).items():
        prob = jm.problems.paper(task)
        for method, n_evals in e.items():
            cols, rows = read_csv(out / f"{task}_{method}_per_seed.csv")
            assert cols == ["seed", "best_L1", "best_L2", "best_theta2", "best_reward", "best_reward_f64",
                            "greedy_L1", "greedy_L2", "greedy_theta2", "greedy_reward", "greedy_reward_f64",
                            "evaluations"]
            assert [int(r["seed"]) for r in rows] == [1, 2]
            assert all(int(r["evaluations"]) == n_evals for r in rows)
            t = per_seed(out, task, method)
            for which in ("best", "greedy"):
                d = np.stack([t[f"{which}_L1"], t[f"{which}_L2"], t[f"{which}_theta2"]], -1)
                r = np.asarray(jm.reward(jnp.asarray(d), prob.task, kind=prob.kind, n_points=prob.n_points))
                # the design (rounded to float32 by the run) scores what the table says, to float32 accuracy
                np.testing.assert_allclose(r, t[f"{which}_reward_f64"], atol=2e-6)
                np.testing.assert_allclose(t[f"{which}_reward"], t[f"{which}_reward_f64"], atol=2e-6)
            if task == "circle":  # w_norm = sin 2 phi on the phi space
                phi = np.arctan2(t["best_L2"], t["best_L1"])
                np.testing.assert_allclose(t["best_reward_f64"], np.sin(2 * phi), atol=1e-6)


def test_circle_summary_is_the_mean_of_the_canonical_per_seed_designs(quick):
    out = quick["out"]
    cols, rows = read_csv(out / "circle_summary_methods.csv")
    assert cols == ["Method", "phi_deg", "L1_m", "L2_m", "w_norm"]
    assert [r["Method"] for r in rows] == [r for r in CIRCLE_ORDER if NAMES[r] in quick["protocol"].circle_methods]
    for r in rows:
        t = per_seed(out, "circle", NAMES[r["Method"]])
        l1, l2 = canonical(t["best_L1"], t["best_L2"])
        assert float(r["L1_m"]) == pytest.approx(l1.mean(), abs=1e-12)
        assert float(r["L2_m"]) == pytest.approx(l2.mean(), abs=1e-12)
        assert float(r["L1_m"]) >= float(r["L2_m"])
        assert float(r["phi_deg"]) == pytest.approx(np.degrees(np.arctan2(l2, l1)).mean(), abs=1e-9)
        assert float(r["w_norm"]) == pytest.approx(t["best_reward_f64"].mean(), abs=1e-12)
        assert float(r["w_norm"]) <= 1 + 1e-12  # sin 2 phi never exceeds 1 (float64 rewards)
        assert abs(float(r["phi_deg"]) - 45) < 1.0  # every method's BEST is near 45 degrees


@pytest.mark.parametrize("task", ["ellipse", "rectangle"])
def test_combined_table_is_mean_and_std_of_the_canonical_per_seed_designs(quick, task):
    out = quick["out"]
    cols, rows = read_csv(out / f"combined_{task}_hybrid_algos_L1L2R.csv")
    assert cols == ["Algo", "L1_mean", "L1_std", "L2_mean", "L2_std", "R_mean", "R_std"]
    assert [r["Algo"] for r in rows] == [r for r in SHAPE_ORDER if NAMES[r] in quick["protocol"].shape_methods]
    for r in rows:
        t = per_seed(out, task, NAMES[r["Algo"]])
        l1, l2 = canonical(t["best_L1"], t["best_L2"])
        for name, x in (("L1", l1), ("L2", l2), ("R", t["best_reward_f64"])):
            assert float(r[f"{name}_mean"]) == pytest.approx(float(np.mean(x)), abs=1e-12)
            assert float(r[f"{name}_std"]) == pytest.approx(float(np.std(x, ddof=1)), abs=1e-12)
        assert float(r["L1_mean"]) >= float(r["L2_mean"])


def test_ground_truth_and_the_baselines_closed_form_designs_and_rewards(quick, x64):
    cols, rows = read_csv(quick["out"] / "ground_truth.csv")
    assert cols[:5] == ["task", "kind", "L1", "L2", "reward"]
    assert {"equal_dex_L1", "equal_dex_L2", "equal_dex_reward", "band_match_L1", "band_match_L2",
            "band_match_reward"} <= set(cols)
    assert [r["task"] for r in rows] == ["circle", "ellipse", "rectangle"]
    g = {r["task"]: {k: (float(v) if k not in ("task", "kind") else v) for k, v in r.items()} for r in rows}
    # the paper's Table 7: equal-dex L* = sqrt(E[r^2] / 2), band-match ((a + b) / 2, (a - b) / 2)
    a, b = 0.40, 0.25
    w, h = 0.70, 0.40
    er2 = {"ellipse": (a**2 + b**2) / 2, "rectangle": (w**3 + 3 * w * h**2 + 3 * h * w**2 + h**3) / (12 * (w + h))}
    band = {"ellipse": (b, a), "rectangle": (h / 2, math.hypot(w, h) / 2)}
    tasks = {"ellipse": jm.Ellipse(a, b), "rectangle": jm.Rectangle(w, h)}
    for t in ("ellipse", "rectangle"):
        ls = math.sqrt(er2[t] / 2)
        lo, hi = band[t]
        assert g[t]["equal_dex_L1"] == pytest.approx(ls, abs=1e-12) and g[t]["equal_dex_L2"] == pytest.approx(ls, abs=1e-12)
        assert g[t]["band_match_L1"] == pytest.approx((hi + lo) / 2, abs=1e-12)
        assert g[t]["band_match_L2"] == pytest.approx((hi - lo) / 2, abs=1e-12)
        for base, design in (("equal_dex", (ls, ls)), ("band_match", ((hi + lo) / 2, (hi - lo) / 2))):
            r = float(jm.reward(jnp.array([*design, 1.234]), tasks[t]))  # theta2 is redundant
            assert g[t][f"{base}_reward"] == pytest.approx(r, abs=1e-12)
        # the optimum: its reward is the reward of its design, and it beats both baselines
        assert g[t]["reward"] == pytest.approx(float(jm.reward(jnp.array([g[t]["L1"], g[t]["L2"], 0.0]), tasks[t])), abs=1e-12)
        assert g[t]["reward"] > max(g[t]["equal_dex_reward"], g[t]["band_match_reward"]) + 0.1
        assert g[t]["L1"] >= g[t]["L2"]
    # the circle's analytical optimum: L1 = L2 = R / sqrt(2), w_norm = 1
    assert g["circle"]["L1"] == pytest.approx(0.40 / math.sqrt(2), abs=1e-6)
    assert g["circle"]["L2"] == pytest.approx(0.40 / math.sqrt(2), abs=1e-6)
    assert g["circle"]["reward"] == pytest.approx(1.0, abs=1e-12)


def test_no_method_beats_the_ground_truth_and_the_gaps_are_recomputed(quick):
    out = quick["out"]
    _, gt_rows = read_csv(out / "ground_truth.csv")
    opt = {r["task"]: float(r["reward"]) for r in gt_rows}
    cols, rows = read_csv(out / "gaps.csv")
    assert len(rows) == len(ex.plan(quick["protocol"]))
    for r in rows:
        t = per_seed(out, r["task"], NAMES[r["method"]])
        gap, ggap = opt[r["task"]] - t["best_reward_f64"], opt[r["task"]] - t["greedy_reward_f64"]
        assert gap.min() > -1e-9 and ggap.min() > -1e-9  # float64 rewards: nobody beats the optimum
        assert float(r["best_gap_median"]) == pytest.approx(float(np.median(gap)), abs=1e-12)
        assert float(r["best_gap_max"]) == pytest.approx(float(gap.max()), abs=1e-12)
        assert float(r["greedy_gap_median"]) == pytest.approx(float(np.median(ggap)), abs=1e-12)
    # methods that must reach the optimum even in the quick protocol
    by = {(r["task"], r["method"]): r for r in rows}
    for task in ("ellipse", "rectangle"):
        for m in ("CMA-ES", "Gradient"):
            assert float(by[(task, m)]["best_gap_max"]) < 1e-5


def test_summary_has_every_table_the_gaps_wall_time_jax_version_and_device(quick):
    text = (quick["out"] / "summary.md").read_text()
    for title in ("## Ground truth and the paper's baselines", "## Circle (φ benchmark, w_norm = sin 2φ), BEST",
                  "## Circle (φ benchmark, w_norm = sin 2φ), GREEDY", "## Ellipse (r_hyb), BEST",
                  "## Ellipse (r_hyb), GREEDY", "## Rectangle (r_hyb), BEST", "## Rectangle (r_hyb), GREEDY",
                  "## Gaps to the ground truth", "## Per-seed results"):
        assert title in text
    assert re.search(r"wall time of the run: \*\*[0-9.]+ s\*\*", text)
    assert f"jax {jax.__version__} on " in text and jax.devices()[0].platform in text
    for fig in FIGURES:
        assert f"]({fig})" in text  # every figure is shown
    # each method's BEST gap in the ellipse table equals optimum - R_mean from the CSVs
    _, gt_rows = read_csv(quick["out"] / "ground_truth.csv")
    opt = {r["task"]: float(r["reward"]) for r in gt_rows}
    _, rows = read_csv(quick["out"] / "combined_ellipse_hybrid_algos_L1L2R.csv")
    section = text.split("## Ellipse (r_hyb), BEST")[1].split("##")[0]
    for r in rows:
        cells = next(ln for ln in section.splitlines() if ln.startswith(f"| {r['Algo']} |")).split("|")
        assert float(cells[-2]) == pytest.approx(opt["ellipse"] - float(r["R_mean"]), rel=0.06, abs=1e-9)


# ----------------------------------------------------------------------------------------------
# CLI conventions


def run_cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    cap = capsys.readouterr()
    return exc.value.code, cap.out, cap.err


def test_help_lists_every_flag(capsys):
    code, out, _ = run_cli(["reproduce", "--help"], capsys)
    assert code == 0
    for flag in ("--out", "--quick", "--seeds", "--episodes", "--methods", "--force"):
        assert flag in out
    code, out, _ = run_cli(["--help"], capsys)
    assert code == 0 and "reproduce" in out


@pytest.mark.parametrize(
    "args, words",
    [
        (["--episodes", "0"], "--episodes"),
        (["--episodes", "x"], "--episodes"),
        (["--quick", "--episodes", "100"], "at least|>= 128"),
        (["--seeds", "1", "1"], "distinct"),
        (["--seeds", "-1"], "seeds must lie in"),
        (["--seeds", str(2**64)], "seeds must lie in"),
        (["--seeds", "a"], "--seeds"),
        (["--bogus"], "--bogus"),
        (["--methods", "random"], "--methods.*random"),
        (["--methods", "sac", "sac"], "--methods.*distinct"),
    ],
)
def test_bad_values_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, args, words):
    out = tmp_path / "out"
    code, stdout, err = run_cli(["reproduce", "--out", str(out), *args], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxmorph: error:") and re.search(words, lines[0])
    assert not out.exists()


def test_missing_out_a_file_out_and_a_non_empty_out_exit_2(tmp_path, capsys):
    code, _, err = run_cli(["reproduce", "--quick"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--out" in err
    f = tmp_path / "file"
    f.write_text("x")
    code, _, err = run_cli(["reproduce", "--out", str(f)], capsys)
    assert code == 2 and "not a directory" in err and len(err.strip().splitlines()) == 1
    d = tmp_path / "full"
    d.mkdir()
    (d / "keep.txt").write_text("mine")
    code, _, err = run_cli(["reproduce", "--out", str(d), "--quick"], capsys)
    assert code == 2 and "--force" in err and len(err.strip().splitlines()) == 1
    assert (d / "keep.txt").read_text() == "mine" and len(list(d.iterdir())) == 1
    code, _, err = run_cli(["frobnicate"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1


def test_ctrl_c_keeps_the_finished_runs_csvs_complete(tmp_path, capsys, monkeypatch):
    """Ctrl-C is a KeyboardInterrupt in the main thread; it arrives here during the third run."""
    tiny = ex.Protocol(seeds=(1, 2), episodes=128, tasks=("circle",), circle_methods=("grid", "gradient", "cmaes"),
                       label="tiny")
    monkeypatch.setattr(ex, "quick", lambda **kw: tiny)
    real, out = ex.run_one, tmp_path / "out"
    first_two = [out / "circle_grid_per_seed.csv", out / "circle_gradient_per_seed.csv"]

    def run_one(protocol, planned):  # the third run is interrupted once the first two are on disk
        if planned.method == "cmaes":
            t0 = time.monotonic()
            while not all(p.exists() for p in first_two) and time.monotonic() - t0 < 120:
                time.sleep(0.01)
            raise KeyboardInterrupt
        return real(protocol, planned)

    monkeypatch.setattr(ex, "run_one", run_one)
    assert cli.main(["reproduce", "--out", str(out), "--quick"]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err
    names = sorted(p.name for p in out.iterdir())
    assert names == ["circle_gradient_per_seed.csv", "circle_grid_per_seed.csv", "ground_truth.csv"]
    for m in ("grid", "gradient"):
        cols, rows = read_csv(out / f"circle_{m}_per_seed.csv")
        assert len(cols) == 12 and [r["seed"] for r in rows] == ["1", "2"]
        assert all(len(r) == 12 and all(v != "" for v in r.values()) for r in rows)
    _, rows = read_csv(out / "ground_truth.csv")
    assert [r["task"] for r in rows] == ["circle"]


def test_a_full_disk_ends_with_one_line_naming_the_file_and_keeps_what_was_written(tmp_path, capsys, monkeypatch):
    """ENOSPC on the third file written in the output directory (after ground_truth.csv and a
    first run's CSV; the compilation cache's files elsewhere are not counted)."""
    tiny = ex.Protocol(seeds=(1, 2), episodes=128, tasks=("circle",), circle_methods=("grid", "gradient", "cmaes"),
                       label="tiny")
    monkeypatch.setattr(ex, "quick", lambda **kw: tiny)
    real_fsync, calls = report.os.fsync, []
    out = tmp_path / "out"

    def fsync(fd):
        if Path(os.readlink(f"/proc/self/fd/{fd}")).parent == out:
            calls.append(fd)
            if len(calls) == 3:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_fsync(fd)

    monkeypatch.setattr(report.os, "fsync", fsync)
    code, _, err = run_cli(["reproduce", "--out", str(out), "--quick"], capsys)
    monkeypatch.undo()
    lines = err.strip().splitlines()
    assert code == 2 and lines[-1].startswith("jaxmorph: error: cannot write ")
    assert "No space left on device (the disk is full)" in lines[-1] and "1 finished runs' per-seed CSVs" in lines[-1]
    failed = Path(lines[-1].split("cannot write ")[1].split(":")[0])
    assert failed.parent == out and not failed.exists()
    names = sorted(p.name for p in out.iterdir())  # no temporary file; the two written files intact
    assert len(names) == 2 and "ground_truth.csv" in names and not any(n.endswith(".tmp") for n in names)
    (run_csv,) = [out / n for n in names if n != "ground_truth.csv"]
    _, rows = read_csv(run_csv)
    assert [r["seed"] for r in rows] == ["1", "2"] and all(v != "" for r in rows for v in r.values())
    assert [r["task"] for r in read_csv(out / "ground_truth.csv")[1]] == ["circle"]


def test_an_out_name_too_long_for_the_filesystem_exits_2_naming_it(tmp_path, capsys):
    long = tmp_path / ("x" * 300)
    code, _, err = run_cli(["reproduce", "--out", str(long), "--quick"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--out" in err and "x" * 300 in err and "too long" in err


def test_ctrl_c_on_the_command_line_exits_130_at_once_without_a_traceback(tmp_path):
    """The runs in flight are not waited for (their results would not be written), and a second
    Ctrl-C finds nothing left to interrupt: no exit handler prints a traceback."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    for second in (False, True):
        proc = subprocess.Popen([sys.executable, "-m", "jaxmorph.cli", "reproduce", "--out", str(tmp_path / str(second)),
                                 "--quick", "--no-cache"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env, cwd=ROOT)
        assert proc.stdout.readline().startswith("jaxmorph reproduce (quick)")  # running: compiling runs
        time.sleep(1.0)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        if second:
            time.sleep(0.2)
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err[-2000:]
        assert time.monotonic() - t0 < 3  # not after the runs in flight (each compiles for seconds)
        assert "interrupted" in err and "Traceback" not in err and "Exception ignored" not in err


# ----------------------------------------------------------------------------------------------
# atomic files


def test_a_failed_write_leaves_the_previous_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "t.csv"
    report.write_csv(path, ex.Table(("a", "b"), [(1, 2.5)]))
    before = path.read_text()
    assert before == "a,b\n1,2.5\n"

    def boom(*_):
        raise OSError("disk full")

    monkeypatch.setattr(report.os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        report.write_csv(path, ex.Table(("a", "b"), [(3, 4.5)] * 1000))
    monkeypatch.undo()
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["t.csv"]

    def interrupt(*_):
        raise KeyboardInterrupt

    monkeypatch.setattr(report.os, "replace", interrupt)
    with pytest.raises(KeyboardInterrupt):
        report.write_csv(tmp_path / "new.csv", ex.Table(("a",), [(1,)]))
    monkeypatch.undo()
    assert [p.name for p in tmp_path.iterdir()] == ["t.csv"]


def test_a_table_that_fails_to_render_creates_no_file(tmp_path):
    class Bad:
        def __str__(self):
            raise RuntimeError("cannot render")

    with pytest.raises(RuntimeError):
        report.write_csv(tmp_path / "bad.csv", ex.Table(("a",), [(1,), (Bad(),)]))
    assert list(tmp_path.iterdir()) == []


def test_floats_round_trip_exactly(tmp_path):
    x = [0.1, 1 / 3, float(np.float32(0.6486843)), 1e-300, float("nan")]
    report.write_csv(tmp_path / "f.csv", ex.Table(("x",), [(v,) for v in x]))
    _, rows = read_csv(tmp_path / "f.csv")
    back = [float(r["x"]) for r in rows]
    assert back[:4] == x[:4] and math.isnan(back[4])


def test_importing_report_leaves_the_umask_alone_and_files_get_the_usual_mode(tmp_path):
    code = textwrap.dedent(
        """
        import os, sys
        real = os.umask
        def forbidden(mask):
            raise AssertionError("os.umask called at import")
        os.umask = forbidden
        import jaxmorph.report as report
        os.umask = real
        for mask in (0o027, 0o002):
            os.umask(mask)
            path = report.atomic_write(os.path.join(sys.argv[1], f"f{mask:o}.csv"), "a\\n")
            mode = os.stat(path).st_mode & 0o777
            assert mode == 0o666 & ~mask, (oct(mask), oct(mode))
            assert os.umask(mask) == mask  # the write did not change it
        print("ok")
        """
    )
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip() == "ok"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["f2.csv", "f27.csv"]


def test_a_user_registered_method_gets_its_own_name_in_tables_and_figures(tmp_path, monkeypatch):
    from jaxmorph.methods import registry

    monkeypatch.setitem(registry._REGISTRY, "my-search", registry.lookup("random"))  # a user's method
    # the quick protocol's seeds and budget: its CMA-ES program (compiled by the quick run) is reused
    protocol = ex.Protocol(seeds=ex.QUICK_SEEDS, episodes=ex.QUICK_EPISODES, tasks=("ellipse",),
                           shape_methods=("my-search", "cmaes"), label="user")
    outcome = ex.run(protocol)
    paths = report.write_all(tmp_path, outcome)
    names = {p.name for p in paths}
    assert {"training_curves_ellipse.png", "annulus_ellipse.png", "morphology_ellipse.png"} <= names
    assert ex.gap_table(outcome).column("method") == ["my-search", "CMA-ES"]
    assert "| my-search |" in (tmp_path / "summary.md").read_text()
