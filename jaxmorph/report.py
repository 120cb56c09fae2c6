"""CSV tables, ``summary.md`` and matplotlib figures of a protocol :class:`~jaxmorph.experiments.Outcome`.

Every file is written atomically (to a temporary file in the same folder, then ``os.replace``), so
a reader never sees a half-written CSV or PNG, whatever interrupts the run. Floats are written with
``repr`` (shortest round trip), so a CSV read back gives the exact numbers the run produced.

Matplotlib is imported only when a figure is drawn, with the non-interactive Agg backend.
"""

from __future__ import annotations

import csv
import functools
import io
import math
import os
from pathlib import Path
from typing import Iterable

import numpy as np

from jaxmorph import experiments as ex
from jaxmorph._io import _plt, _save, atomic_write  # noqa: F401  (atomic_write re-exported)

__all__ = [
    "atomic_write", "csv_text", "write_csv", "per_seed_name", "write_per_seed", "write_ground_truth",
    "write_tables", "markdown_table", "summary_markdown", "write_summary", "write_figures",
    "write_all", "CIRCLE_SUMMARY", "COMBINED", "COMBINED_GREEDY", "GROUND_TRUTH", "SUMMARY", "FIGURES",
]

CIRCLE_SUMMARY = "circle_summary_methods.csv"
CIRCLE_SUMMARY_GREEDY = "circle_summary_methods_greedy.csv"
COMBINED = "combined_{task}_hybrid_algos_L1L2R.csv"
COMBINED_GREEDY = "combined_{task}_hybrid_algos_L1L2R_greedy.csv"
GROUND_TRUTH = "ground_truth.csv"
GAPS = "gaps.csv"
SUMMARY = "summary.md"
#: Figure files (``{task}`` is filled per task that has the figure).
FIGURES = {
    "training_curves": "training_curves_{task}.png",
    "annulus": "annulus_{task}.png",
    "morphology": "morphology_{task}.png",
    "circle_endpoints": "circle_endpoints.png",
    "circle_abs_error": "circle_abs_error.png",
    "arm": "arm_{task}.png",
}


# ----------------------------------------------------------------------------------------------
# files


def _cell(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return "" if v is None else str(v)


def csv_text(table: ex.Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table.columns)
    for row in table.rows:
        w.writerow([_cell(v) for v in row])
    return buf.getvalue()


def write_csv(path, table: ex.Table) -> Path:
    return atomic_write(path, csv_text(table))


def per_seed_name(task: str, method: str) -> str:
    return f"{task}_{method}_per_seed.csv"


def write_per_seed(out: str | os.PathLike, run: ex.Run) -> Path:
    """The per-seed CSV of one run (written as soon as the run finishes)."""
    return write_csv(Path(out) / per_seed_name(run.task, run.method), ex.per_seed_table(run))


def write_ground_truth(out, truth) -> Path:
    """``ground_truth.csv`` from an Outcome or a ``{task: Truth}`` mapping (written as soon as the
    ground truth is known, before any run)."""
    return write_csv(Path(out) / GROUND_TRUTH, ex.ground_truth_table(truth))


def write_tables(out, outcome: ex.Outcome) -> list[Path]:
    """Every CSV of ``outcome`` (per-seed, circle summary, combined, ground truth, gaps)."""
    out = Path(out)
    paths = [write_per_seed(out, r) for r in outcome.runs.values()]
    paths.append(write_ground_truth(out, outcome))
    if outcome.methods("circle"):
        paths.append(write_csv(out / CIRCLE_SUMMARY, ex.circle_summary(outcome, "best")))
        paths.append(write_csv(out / CIRCLE_SUMMARY_GREEDY, ex.circle_summary(outcome, "greedy")))
    for t in outcome.protocol.tasks:
        if t != "circle" and outcome.methods(t):
            paths.append(write_csv(out / COMBINED.format(task=t), ex.combined_table(outcome, t, "best")))
            paths.append(write_csv(out / COMBINED_GREEDY.format(task=t), ex.combined_table(outcome, t, "greedy")))
    paths.append(write_csv(out / GAPS, ex.gap_table(outcome)))
    return paths


# ----------------------------------------------------------------------------------------------
# summary.md


def _fmt(v, spec: str) -> str:
    if v is None:
        return "—"
    if isinstance(v, (float, np.floating)):
        if math.isnan(v):
            return "nan"
        return format(float(v), spec)
    return str(v)


def markdown_table(table: ex.Table, specs: dict[str, str] | None = None, default: str = ".6g") -> str:
    specs = specs or {}
    lines = ["| " + " | ".join(table.columns) + " |", "|" + "---|" * len(table.columns)]
    for row in table.rows:
        cells = [_fmt(v, specs.get(c, default)) for c, v in zip(table.columns, row)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _pm_table(table: ex.Table, optimum: float) -> str:
    """A combined table as "mean ± std" cells, with the gap of the mean reward to the optimum."""
    lines = ["| Algo | L1 [m] | L2 [m] | R | gap of R_mean |", "|---|---|---|---|---|"]
    for algo, l1, l1s, l2, l2s, r, rs in table.rows:
        lines.append(f"| {algo} | {l1:.5f} ± {_fmt(l1s, '.5f')} | {l2:.5f} ± {_fmt(l2s, '.5f')} | "
                     f"{r:.6f} ± {_fmt(rs, '.1e')} | {optimum - r:.1e} |")
    return "\n".join(lines)


_GT_SPECS = {"L1": ".5f", "L2": ".5f", "reward": ".6f", "equal_dex_L1": ".5f", "equal_dex_L2": ".5f",
             "equal_dex_reward": ".6f", "band_match_L1": ".5f", "band_match_L2": ".5f", "band_match_reward": ".6f"}
_CIRCLE_SPECS = {"phi_deg": ".3f", "L1_m": ".5f", "L2_m": ".5f", "w_norm": ".6f"}
_SEED_SPECS = {c: ".5f" for c in ex.PER_SEED_COLUMNS if c[-2:] in ("L1", "L2") or c.endswith("theta2")}
_SEED_SPECS.update({c: ".7f" for c in ex.PER_SEED_COLUMNS if "reward" in c})


def _figure_lines(files: list[str], task: str | None) -> list[str]:
    keys = ("training_curves", "annulus", "morphology", "arm") if task else ("circle_endpoints", "circle_abs_error")
    names = [FIGURES[k].format(task=task) for k in keys]
    return [f"![{n}]({n})" for n in names if n in files] + [""]


def summary_markdown(outcome: ex.Outcome, files: Iterable[str] = (), command: str | None = None) -> str:
    """``summary.md``: the run's conditions, every table, each method's gap to the ground truth,
    the per-seed rows (folded) and the figures (``files`` names what was written beside it)."""
    p, env = outcome.protocol, outcome.env
    files = sorted(set(files))
    out = [f"# jaxmorph reproduction of the paper's Results ({p.label} protocol)", ""]
    if command:
        out += [f"Command: `{command}`", ""]
    out += [
        f"* date: {env.get('date')}; wall time of the run: **{outcome.wall_s:.1f} s** "
        f"(including compilation{'' if outcome.complete else '; INCOMPLETE: interrupted'})",
        f"* jax {env.get('jax')} on {env.get('device')}; {env.get('machine')}",
        f"* load average (1, 5, 15 min) at start: {env.get('load')}; at end: {env.get('load_end', 'n/a')}",
        f"* seeds {list(p.seeds)}; {p.episodes} episodes per RL run (PPO: the largest multiple of its rollout); "
        f"CMA-ES, PSO and gradient ascent on the ellipse and rectangle get the same budget of {p.episodes} "
        "evaluations (each uses the largest number of whole steps that fits); the circle's grid, PSO, BO, "
        "CMA-ES and gradient ascent use their paper budgets",
        "* designs are canonicalised to L1 >= L2 before averaging; std is the sample std over seeds "
        "(ddof = 1; nan with one seed); R is the BEST reward (best design evaluated) unless a table says GREEDY "
        "(the method's final recommendation)",
        "* the runs are float32; every reward in these tables is the float64 reward of the action the method "
        "returned, so a gap (optimum − reward) is never negative beyond the ground truth's own accuracy",
        f"* ground truth: dense grid + zoom refinement ({'float64' if p.x64_ground_truth else 'float32'})",
        "",
        "## Ground truth and the paper's baselines",
        "",
        markdown_table(ex.ground_truth_table(outcome), _GT_SPECS),
        "",
    ]
    for t in p.tasks:
        g = outcome.truth[t]
        note = " (the circle's band is (R, R): band-match has L2 = 0, not an arm, so its reward is NaN)" \
            if t == "circle" else ""
        out.append(f"* {t}: gap of equal-dex {_fmt(g.reward - g.equal_dex_reward, '.3g')}, "
                   f"of band-match {_fmt(g.reward - g.band_match_reward, '.3g')}{note}")
    out.append("")
    if outcome.methods("circle"):
        opt = outcome.truth["circle"].reward
        for which in ("best", "greedy"):
            tab = ex.circle_summary(outcome, which)
            extra = {"mean_abs_phi_err_deg": [], "gap": []}
            for m, row in zip(outcome.methods("circle"), tab.rows):
                phi = ex.phi_deg(outcome.runs[("circle", m)].designs(which))
                extra["mean_abs_phi_err_deg"].append(float(np.mean(np.abs(phi - 45.0))))
                extra["gap"].append(opt - row[-1])
            wide = ex.Table(tab.columns + tuple(extra), [r + (a, g) for r, a, g in zip(tab.rows, *extra.values())])
            out += [f"## Circle (φ benchmark, w_norm = sin 2φ), {which.upper()}, mean over seeds", "",
                    markdown_table(wide, {**_CIRCLE_SPECS, "mean_abs_phi_err_deg": ".2e", "gap": ".1e"}), ""]
        out += _figure_lines(files, None)[:-1] + _figure_lines(files, "circle")
    for t in p.tasks:
        if t == "circle" or not outcome.methods(t):
            continue
        opt = outcome.truth[t].reward
        for which in ("best", "greedy"):
            out += [f"## {t.capitalize()} (r_hyb), {which.upper()}, mean ± std over seeds "
                    f"(optimum {opt:.6f})", "", _pm_table(ex.combined_table(outcome, t, which), opt), ""]
        out += _figure_lines(files, t)
    gap_specs = {"seconds": ".1f", "best_gap_median": ".1e", "best_gap_max": ".1e", "greedy_gap_median": ".1e",
                 "greedy_gap_max": ".1e"}
    gap_specs.update({f"evals_to_{tol:g}": ".0f" for tol in ex.GAP_TOLS})
    out += [
        "## Gaps to the ground truth",
        "",
        f"Per run: evaluations per seed, wall time (all seeds in one jit call, including compilation; "
        f"{env.get('workers', '1')} run(s) shared the CPU at a time), BEST "
        "and GREEDY gap (median and worst over seeds), and the evaluations until the best-so-far gap is "
        "below each threshold (median over the seeds that got there, — if none did; from the run's float32 "
        "rewards).",
        "",
        markdown_table(ex.gap_table(outcome), gap_specs),
        "",
        "## Per-seed results",
        "",
    ]
    for t in p.tasks:
        runs = ex.runs_of(outcome, t)
        if not runs:
            continue
        rows = [(ex.label(r.method),) + row for r in runs for row in ex.per_seed_table(r).rows]
        tab = ex.Table(("method",) + ex.PER_SEED_COLUMNS, rows)
        out += [f"<details><summary>{t}: {len(rows)} rows (designs as returned, not canonicalised)</summary>",
                "", markdown_table(tab, _SEED_SPECS), "", "</details>", ""]
    if files:
        out += ["## Files", "", *[f"* `{f}`" for f in files], ""]
    return "\n".join(out)


def write_summary(out, outcome: ex.Outcome, files: Iterable[str] = (), command: str | None = None) -> Path:
    return atomic_write(Path(out) / SUMMARY, summary_markdown(outcome, files, command))


# ----------------------------------------------------------------------------------------------
# figures

_COLORS = {
    "sac": "tab:blue", "ddpg": "tab:orange", "ppo": "tab:green", "grid": "tab:gray", "pso": "tab:purple",
    "bo": "tab:brown", "cmaes": "tab:red", "gradient": "tab:cyan", "random": "tab:olive",
}
_MARKERS = {"sac": "o", "ddpg": "s", "ppo": "^", "grid": "x", "pso": "D", "bo": "v", "cmaes": "P", "gradient": "*"}


def _sd(x, axis: int = 0):
    """Sample std (ddof = 1) along ``axis``, as in the tables; 0 with a single seed (no band)."""
    x = np.asarray(x, np.float64)
    if x.shape[axis] > 1:
        return np.std(x, axis=axis, ddof=1)
    return np.zeros_like(np.take(x, 0, axis=axis))


def _smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average along the last axis (same length; the first points average fewer)."""
    c = np.cumsum(np.pad(x, [(0, 0)] * (x.ndim - 1) + [(1, 0)]), axis=-1)
    n = np.arange(1, x.shape[-1] + 1)
    lo = np.maximum(n - window, 0)
    return (c[..., n] - c[..., lo]) / (n - lo)


def fig_training_curves(outcome: ex.Outcome, task: str, path) -> Path:
    """Left: RL per-episode reward (moving average) averaged over seeds, +-std band. Right: every
    method's best-so-far gap to the ground truth against evaluations (median over seeds)."""
    plt = _plt()
    opt = outcome.truth[task].reward
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    window = max(1, outcome.protocol.episodes // 100)
    for r in ex.runs_of(outcome, task, ex.RL_METHODS):
        rw = np.asarray(r.result.rewards, np.float64)
        sm = _smooth(np.where(np.isfinite(rw), rw, 0.0), window)  # a NaN or inf episode counts as 0
        keep = np.unique(np.linspace(0, sm.shape[1] - 1, min(sm.shape[1], 600)).astype(int))
        sm = sm[:, keep]  # at most 600 points per curve (the moving average is already smooth)
        mu, sd = sm.mean(0), _sd(sm, 0)
        x = keep + 1
        c = _COLORS.get(r.method)
        a1.plot(x, mu, color=c, lw=1.2, label=ex.label(r.method))
        a1.fill_between(x, mu - sd, mu + sd, color=c, alpha=0.2, lw=0)
    rl = {r.method: np.asarray(r.result.rewards) for r in ex.runs_of(outcome, task, ("sac", "ddpg"))}
    if len(rl) == 2 and rl["sac"].shape == rl["ddpg"].shape:
        same = np.all(rl["sac"] == rl["ddpg"], axis=0)
        k = int(np.argmin(same)) if not same.all() else same.size
        if k >= 10:  # both start with the same uniform-random warm-up episodes (same seeds)
            a1.text(0.02, 0.02, f"SAC and DDPG coincide for their first {k} episodes\n(the same uniform-random "
                    "warm-up, same seeds)", transform=a1.transAxes, fontsize=7, va="bottom")
    a1.axhline(opt, color="k", ls="--", lw=1, label=f"ground truth {opt:.4f}")
    a1.set_xlabel("episode")
    a1.set_ylabel(f"episode reward ({outcome.truth[task].kind}; moving average of {window})")
    a1.set_title(f"{task}: RL training curves, mean ± std over {len(outcome.protocol.seeds)} seeds")
    a1.legend(fontsize=8, loc="lower right")
    floor = 1e-8
    for r in ex.runs_of(outcome, task):
        gap = np.maximum(opt - np.asarray(r.result.curve, np.float64), floor)
        x = np.arange(1, gap.shape[1] + 1)
        a2.loglog(x, np.median(gap, 0), color=_COLORS.get(r.method), lw=1.2, label=ex.label(r.method))
    for tol in ex.GAP_TOLS:
        a2.axhline(tol, color="k", ls=":", lw=0.8)
    a2.set_xlabel("reward evaluations (episodes)")
    a2.set_ylabel(f"best-so-far gap to the optimum\n(median over seeds; floor {floor:g})")
    a2.set_title(f"{task}: every method against the ground truth")
    a2.legend(fontsize=8, loc="lower left", ncol=2)
    fig.tight_layout()
    return _save(fig, path)


def fig_annulus(outcome: ex.Outcome, task: str, path) -> Path:
    """Learned annulus [r_min, r_max] (BEST, mean over seeds, +-std ticks) per method vs the band."""
    plt = _plt()
    truth = outcome.truth[task]
    runs = ex.runs_of(outcome, task)
    lo, hi = ex.annulus(truth.design)
    b, a = truth.band
    fig, ax = plt.subplots(figsize=(1.1 * len(runs) + 3, 4))
    ax.axhspan(b, a, color="tab:green", alpha=0.15, label=f"target band [b, a] = [{b:.3f}, {a:.3f}] m")
    labels = []
    for i, r in enumerate(runs):
        rmin, rmax = ex.annulus(r.designs("best"))
        c = _COLORS.get(r.method)
        ax.vlines(i, rmin.mean(), rmax.mean(), color=c, lw=6, alpha=0.8)
        ax.errorbar([i, i], [rmin.mean(), rmax.mean()], yerr=[_sd(rmin), _sd(rmax)], fmt="none",
                    ecolor="k", capsize=6, lw=1)
        labels.append(ex.label(r.method))
    k = len(runs)
    ax.vlines(k, lo, hi, color="k", lw=6, alpha=0.8)
    for y in (lo, hi):
        ax.axhline(y, color="k", ls=":", lw=0.8)
    ax.plot([], [], "k:", lw=0.8, label=f"optimum's annulus [{lo:.3f}, {hi:.3f}] m")
    labels.append("optimum")
    ax.set_xticks(range(k + 1), labels)
    ax.set_ylabel("radius [m]")
    ax.set_title(f"{task} (r_hyb): learned annulus [|L1 − L2|, L1 + L2], BEST, mean ± std over seeds")
    top = max([hi, a] + [float(np.max(ex.annulus(r.designs("best"))[1])) for r in runs])
    ax.set_ylim(0, top + 0.12)  # room for the legend above the bars
    ax.legend(fontsize=8, loc="upper center", ncol=2)
    ax.set_xlim(-0.6, k + 0.6)
    fig.tight_layout()
    return _save(fig, path, crop=True)  # a legend or title reaches past the axes


def fig_morphology(outcome: ex.Outcome, task: str, path) -> Path:
    """Mean canonical (L1, L2) per method with +-std bars, the optimum, the baselines, L1 = L2."""
    plt = _plt()
    truth = outcome.truth[task]
    fig, ax = plt.subplots(figsize=(7, 5))
    pts = [truth.design[:2], truth.equal_dex[:2], truth.band_match[:2]]
    # canonical designs lie below the diagonal, so the zoom goes in the empty upper-left triangle
    zoom = ax.inset_axes([0.05, 0.57, 0.37, 0.37])
    for r in ex.runs_of(outcome, task):
        d = ex._canonical(r.designs("best"))
        pts.append(d[:, :2].mean(0))
        for a in (ax, zoom):
            a.errorbar(d[:, 0].mean(), d[:, 1].mean(), xerr=_sd(d[:, 0]), yerr=_sd(d[:, 1]),
                       fmt=_MARKERS.get(r.method, "o"), color=_COLORS.get(r.method), ms=7, capsize=3,
                       label=ex.label(r.method))
    half = 0.006  # the inset: +-6 mm around the optimum
    zoom.plot(*truth.design[:2], "k*", ms=16, mfc="none")
    zoom.set_xlim(truth.design[0] - half, truth.design[0] + half)
    zoom.set_ylim(truth.design[1] - half, truth.design[1] + half)
    zoom.set_title("±6 mm around the optimum", fontsize=7)
    zoom.tick_params(labelsize=6)
    for axis in (zoom.xaxis, zoom.yaxis):
        axis.set_major_locator(plt.MaxNLocator(3))
    ax.indicate_inset_zoom(zoom, edgecolor="0.4")
    ax.plot(*truth.design[:2], "k*", ms=16, mfc="none", label="ground truth")
    ax.plot(*truth.equal_dex[:2], "kX", ms=9, label="equal-dex baseline")
    ax.plot(*truth.band_match[:2], "k+", ms=12, mew=2, label="band-match baseline")
    pts = np.array(pts)
    lim = [max(0.0, pts.min() - 0.05), pts.max() + 0.05]
    ax.plot(lim, lim, "k--", lw=1, label="L1 = L2")
    ax.set_xlim(lim)
    ax.set_ylim(lim)
    ax.set_aspect("equal")
    ax.set_xlabel("L1 [m] (canonical, L1 ≥ L2)")
    ax.set_ylabel("L2 [m]")
    ax.set_title(f"{task} (r_hyb): mean morphology over seeds (BEST, bars ± std)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    fig.tight_layout()
    return _save(fig, path)


def fig_circle_endpoints(outcome: ex.Outcome, path) -> Path:
    """Left: sin 2phi with every method's per-seed BEST endpoint. Right: the same near the top,
    1 - w_norm against |phi - 45 deg| on log axes (the analytical curve is 1 - cos 2 delta)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    phi = np.linspace(0, 90, 721)
    a1.plot(phi, np.sin(np.radians(2 * phi)), "k-", lw=1, label="w_norm = sin 2φ")
    a1.axvline(45, color="k", ls="--", lw=1)
    deltas = [1e-6]
    for r in ex.runs_of(outcome, "circle"):
        p = ex.phi_deg(r.designs("best"))
        w = r.rewards64("best")
        kw = dict(color=_COLORS.get(r.method), marker=_MARKERS.get(r.method, "o"), ls="none", ms=7,
                  label=ex.label(r.method), alpha=0.8)
        a1.plot(p, w, **kw)
        d = np.abs(p - 45)
        a2.plot(np.maximum(d, 1e-6), np.maximum(1 - w, 1e-16), **kw)
        deltas += list(d)
    dd = np.logspace(-6, np.log10(max(max(deltas) * 2, 1e-3)), 200)
    a2.plot(dd, 1 - np.cos(np.radians(2 * dd)), "k-", lw=1, label="1 − cos 2δ (analytical)")
    a1.set_xlabel("φ [deg] (canonical, atan2(L2, L1) with L1 ≥ L2)")
    a1.set_ylabel("w_norm (relative manipulability)")
    a1.set_title("circle: method endpoints (BEST) on sin 2φ; dashed φ = 45°")
    a1.legend(fontsize=8, loc="lower center", ncol=2)
    a2.set_xscale("log")
    a2.set_yscale("log")
    a2.set_xlabel("|φ − 45°| [deg] (floor 1e-6)")
    a2.set_ylabel("1 − w_norm (float64 rewards; floor 1e-16)")
    a2.set_title("near the optimum")
    a2.legend(fontsize=8, loc="upper left", ncol=2)
    fig.tight_layout()
    return _save(fig, path)


def fig_circle_abs_error(outcome: ex.Outcome, path) -> Path:
    """|phi - 45 deg| per method for BEST (top) and GREEDY (bottom): seeds as points, mean as bar."""
    plt = _plt()
    runs = ex.runs_of(outcome, "circle")
    fig, axes = plt.subplots(2, 1, figsize=(1.0 * len(runs) + 4, 6), sharex=True)
    floor = 1e-6
    for ax, which in zip(axes, ("best", "greedy")):
        for i, r in enumerate(runs):
            d = np.abs(ex.phi_deg(r.designs(which)) - 45)
            c = _COLORS.get(r.method)
            ax.bar(i, max(d.mean(), floor), color=c, alpha=0.5)
            ax.plot(np.full(d.shape, i) + np.linspace(-0.15, 0.15, d.size), np.maximum(d, floor), "k.", ms=5)
        ax.set_yscale("log")
        ax.set_ylabel(f"|φ − 45°| [deg], {which.upper()}")
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title("circle: absolute deviation from the analytical optimum (bars: mean; dots: seeds; "
                      f"floor {floor:g})", fontsize=9)
    axes[0].plot([], [], "k.", label="one seed")
    axes[0].legend(fontsize=8)
    axes[1].set_xticks(range(len(runs)), [ex.label(r.method) for r in runs])
    axes[1].set_xlabel("method")
    fig.tight_layout()
    return _save(fig, path, crop=True)  # a legend or title reaches past the axes


@functools.cache
def _path_and_poses():
    """``(task, lengths, n_poses) -> (points, angles, ok)``: the task's 720 path samples and the
    elbow-up IK at ``n_poses`` of them, spread evenly, as one compiled program (called eagerly,
    its few dozen operations would each compile one of their own)."""
    import jax

    from jaxmorph.kinematics import inverse_kinematics

    def path_and_poses(task, lengths, n_poses):
        pts = task.sample(720)
        angles, ok = inverse_kinematics(lengths, pts[np.linspace(0, 720, n_poses, endpoint=False).astype(int)])
        return pts, angles, ok

    return jax.jit(path_and_poses, static_argnums=2)


def fig_arm(outcome: ex.Outcome, task: str, path, n_poses: int = 8) -> Path:
    """The 2R arm at the ground-truth optimum over its task path (elbow-up IK poses)."""
    import jax.numpy as jnp

    import jaxmorph as jm

    plt = _plt()
    truth = outcome.truth[task]
    problem = jm.problems.paper(task)
    l1, l2 = float(truth.design[0]), float(truth.design[1])
    pts, angles, ok = _path_and_poses()(problem.task, jnp.asarray([l1, l2]), n_poses)
    pts, angles, ok = np.asarray(pts, np.float64), np.asarray(angles, np.float64), np.asarray(ok)
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    t = np.linspace(0, 2 * np.pi, 361)
    for rad, ls, lab in ((abs(l1 - l2), ":", "r_min = |L1 − L2|"), (l1 + l2, "--", "r_max = L1 + L2")):
        ax.plot(rad * np.cos(t), rad * np.sin(t), color="gray", ls=ls, lw=1, label=f"{lab} = {rad:.3f} m")
    ax.plot(np.r_[pts[:, 0], pts[:1, 0]], np.r_[pts[:, 1], pts[:1, 1]], color="tab:green", lw=2, label="task path")
    for (t1, t2), good in zip(angles, ok):
        elbow = np.array([l1 * np.cos(t1), l1 * np.sin(t1)])
        tip = elbow + l2 * np.array([np.cos(t1 + t2), np.sin(t1 + t2)])
        ax.plot([0, elbow[0], tip[0]], [0, elbow[1], tip[1]], "-o", color="tab:blue" if good else "tab:red",
                lw=1.5, ms=3, alpha=0.8)
    ax.plot([], [], "-o", color="tab:blue", ms=3, label="arm (elbow-up IK)")
    ax.plot(0, 0, "ks", ms=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{task}: 2R arm at the optimum L1 = {l1:.4f} m, L2 = {l2:.4f} m\n"
                 f"({truth.kind} reward {truth.reward:.6f})", fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return _save(fig, path)


def write_figures(out, outcome: ex.Outcome) -> list[Path]:
    """Every figure for the tasks and methods present in ``outcome``."""
    out = Path(out)
    paths = []
    for t in outcome.protocol.tasks:
        if outcome.methods(t):
            paths.append(fig_training_curves(outcome, t, out / FIGURES["training_curves"].format(task=t)))
            if t != "circle":
                paths.append(fig_annulus(outcome, t, out / FIGURES["annulus"].format(task=t)))
                paths.append(fig_morphology(outcome, t, out / FIGURES["morphology"].format(task=t)))
        paths.append(fig_arm(outcome, t, out / FIGURES["arm"].format(task=t)))
    if outcome.methods("circle"):
        paths.append(fig_circle_endpoints(outcome, out / FIGURES["circle_endpoints"]))
        paths.append(fig_circle_abs_error(outcome, out / FIGURES["circle_abs_error"]))
    return paths


def write_all(out, outcome: ex.Outcome, figures: bool = True, command: str | None = None) -> list[Path]:
    """Tables, figures and ``summary.md`` (written last, listing the others)."""
    out = Path(out)
    paths = write_tables(out, outcome)
    if figures:
        paths += write_figures(out, outcome)
    paths.append(write_summary(out, outcome, [p.name for p in paths] + [SUMMARY], command))
    return paths
