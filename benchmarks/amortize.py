"""A designer trained through the reward vs contextual PPO vs L-BFGS and CMA-ES run per task.

Run:  python benchmarks/amortize.py [--quick] [--families ellipse rectangle] [--tasks 200]
      [--steps 3000] [--finetune 1000] [--batch 256] [--no-ppo] [--figure docs/figures/amortize.png]

For each family (the paper's ellipse and rectangle, each as a distribution of sizes around the
paper's task; ``jaxmorph.designer.EllipseFamily()`` and ``RectangleFamily()``):

1. ``--tasks`` unseen tasks drawn from the family (another key than any training draw); each one's
   optimum by ``jaxmorph.ground_truth.optimum`` (dense grid + zoom, float64, on the paper's box).
2. The designer: ``jm.amortize(family)`` (ordered space, r_hyb, ``--steps`` Adam steps of
   ``--batch`` fresh tasks, then ``--finetune`` steps of ``4 x --batch``), float32; its answers are
   re-scored in float64 on each task. 0 evaluations per new task.
3. Contextual PPO (the paper's settings, ``preset="paper"``, ordered space) trained on a pool of
   16,384 tasks of the same family with the same number of reward evaluations as the designer; its
   GREEDY answers scored the same way.
4. Per task: L-BFGS from the centre (``jm.optimize("gradient")``, 60 evaluations) and CMA-ES (the
   paper's settings, 720 evaluations), float32 as the library runs them, BEST re-scored in float64.
5. L-BFGS warm-started from the designer's answer vs from the centre, in float64: evaluations until
   the best-so-far is within 1e-6 of the optimum.

Every gap is ``reference - float64 reward``, the reference being the ground truth or, where some
method's answer scores higher still (by at most the ground truth's own tolerance), that answer:
so no gap is negative. The time for 1,000 new tasks is training (where there is any) plus answering
1,000 tasks: for the designer and PPO one batched call (measured); for L-BFGS and CMA-ES 1,000
times the measured time per task.

Then a family whose optimum jumps (ellipses a = 0.40 m, b in [0.06, 0.20] m, with W_unr = 0.3: a
small arm that gives up the samples nearest the base against a full-coverage arm): the true optimum
and the designer's answer along b. The figure (``--figure``) shows the designer's L1 and L2 across
the ellipse family and across the jump, next to the true optima.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxmorph as jm
from jaxmorph import designer as am
from jaxmorph import contextual as cx
from jaxmorph.ground_truth import optimum, score
from jaxmorph.methods import ppo

FAMILIES = {"ellipse": am.EllipseFamily, "rectangle": am.RectangleFamily, "circle": am.CircleFamily}
TOL_WARM = 1e-6


def _timed(fn, repeat=1):
    out = fn()
    jax.block_until_ready(out)
    t0 = time.perf_counter()
    for _ in range(repeat):
        out = fn()
        jax.block_until_ready(out)
    return out, (time.perf_counter() - t0) / repeat


def truths(base, tasks, resolution=201):
    return [optimum(base.replace(task=cx.task_at(tasks, i)), resolution=resolution, x64=True)
            for i in range(cx.pool_size(tasks))]


def run_family(name, args, base):
    family = FAMILIES[name]()
    unseen = family.sample(jax.random.PRNGKey(12345), args.tasks)
    test = base.replace(task=unseen)
    t0 = time.perf_counter()
    gts = truths(base, unseen)
    opt = np.array([g.reward for g in gts])
    t_gt = time.perf_counter() - t0
    rows, scores = {}, {}

    # -- the designer ---------------------------------------------------------------------------
    out = am.amortize(family, steps=args.steps, batch=args.batch, finetune_steps=args.finetune, seed=args.seed)
    designer = out.designer
    answer = jax.jit(lambda d, t: d.box_action(t))
    scores["designer"] = score(test, answer(designer, unseen))
    one = cx.task_at(unseen, 0)
    _, t_one = _timed(lambda: answer(designer, one), repeat=200)
    new = family.sample(jax.random.PRNGKey(999), 1000)
    t0 = time.perf_counter()
    jax.block_until_ready(answer(designer, new))
    t_compile = time.perf_counter() - t0
    _, t_1000 = _timed(lambda: answer(designer, new), repeat=5)
    rows["designer"] = dict(train_evals=out.n_evals, train_s=out.seconds, evals=0, per_task=t_one,
                            total=out.seconds + t_compile + t_1000)

    # -- contextual PPO, same family, same budget ---------------------------------------------
    if not args.no_ppo:
        pool = family.sample(jax.random.PRNGKey(2024), 16384)
        prob = base.replace(task=pool, space=am.OrderedSpace(), name=f"{name}-pool")
        t0 = time.perf_counter()
        res = jm.optimize("ppo", prob, seeds=(args.seed + 1,), budget=out.n_evals, preset="paper")
        jax.block_until_ready(res.best_reward)
        t_ppo = time.perf_counter() - t0
        params = jax.tree_util.tree_map(lambda x: x[0], res.extras)
        space = am.OrderedSpace()
        act = jax.jit(lambda p, t: base.space.from_design(space.to_design(ppo.policy_action(p, t.context()))))
        scores["contextual PPO"] = score(test, act(params, unseen))
        _, t_one = _timed(lambda: act(params, one), repeat=200)
        t0 = time.perf_counter()
        jax.block_until_ready(act(params, new))
        t_c = time.perf_counter() - t0
        _, t_1000 = _timed(lambda: act(params, new), repeat=5)
        rows["contextual PPO"] = dict(train_evals=res.n_evals, train_s=t_ppo, evals=0, per_task=t_one,
                                      total=t_ppo + t_c + t_1000)

    # -- per-task search ------------------------------------------------------------------------
    for label, method, budget in (("L-BFGS per task", "gradient", 60), ("CMA-ES per task", "cmaes", 720)):
        best = []
        jm.optimize(method, base.replace(task=cx.task_at(unseen, 0)), seeds=(0,), budget=budget)  # compile
        t0 = time.perf_counter()
        for i in range(args.tasks):
            r = jm.optimize(method, base.replace(task=cx.task_at(unseen, i)), seeds=(0,), budget=budget)
            best.append(np.asarray(r.best_action[0]))
        t_task = (time.perf_counter() - t0) / args.tasks
        scores[label] = score(test, np.stack(best))
        rows[label] = dict(train_evals=0, train_s=0.0, evals=budget, per_task=t_task, total=1000 * t_task)

    # -- warm start: L-BFGS from the designer vs from the centre, float64 ------------------------
    warm, cold = [], []
    with jax.enable_x64(True):
        starts = np.asarray(designer.box_action(unseen))
        for i in range(args.tasks):  # the task's parameters as float64 host numbers
            task = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), cx.task_at(unseen, i))
            p = base.replace(task=task)
            _, rw = am.warm_lbfgs(p, jnp.asarray(starts[i], jnp.float64), 60)
            _, rc = am.warm_lbfgs(p, jnp.zeros(3, jnp.float64), 60)
            warm.append(np.asarray(rw))
            cold.append(np.asarray(rc))

    # -- reference and gaps -----------------------------------------------------------------------
    ref = np.max(np.stack([opt, *scores.values(), np.max(np.stack(warm), 1), np.max(np.stack(cold), 1)]), 0)
    gaps = {k: ref - s for k, s in scores.items()}
    ev_warm = np.array([am.evals_to_gap(w, ref[i], TOL_WARM) for i, w in enumerate(warm)], float)
    ev_cold = np.array([am.evals_to_gap(c, ref[i], TOL_WARM) for i, c in enumerate(cold)], float)
    return dict(family=family, unseen=unseen, designer=out, rows=rows, gaps=gaps, t_gt=t_gt,
                raised=float(np.max(ref - opt)), ev_warm=ev_warm, ev_cold=ev_cold, gts=gts)


def report(name, r, args):
    fam = r["family"]
    print(f"\n== {name} family: " + ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in fam.ranges.items()
                                        if lo != hi) + f"; {args.tasks} unseen tasks")
    print(f"ground truth: jaxmorph.ground_truth.optimum (resolution 201, float64), {r['t_gt'] / args.tasks:.2f} s "
          f"per task; raised by at most {r['raised']:.1e} where an answer scored higher")
    hdr = (f"{'method':<17} {'train evals':>11} {'train s':>8} {'evals/task':>10} {'s/task':>9} "
           f"{'gap median':>10} {'gap p95':>9} {'gap max':>9} {'1000 tasks s':>12}")
    print(hdr)
    print("-" * len(hdr))
    for k, row in r["rows"].items():
        g = r["gaps"][k]
        print(f"{k:<17} {row['train_evals']:>11,d} {row['train_s']:>8.1f} {row['evals']:>10d} {row['per_task']:>9.2e} "
              f"{np.median(g):>10.2e} {np.percentile(g, 95):>9.2e} {g.max():>9.2e} {row['total']:>12.1f}")
    w, c = r["ev_warm"], r["ev_cold"]
    ok_w, ok_c = w > 0, c > 0
    print(f"L-BFGS (float64) to within {TOL_WARM:g}: from the designer median {np.median(w[ok_w]):.0f} evaluations "
          f"(mean {w[ok_w].mean():.1f}, {int((~ok_w).sum())} task(s) not within 60), from the centre median "
          f"{np.median(c[ok_c]):.0f} (mean {c[ok_c].mean():.1f}, {int((~ok_c).sum())} not within 60): "
          f"{c[ok_c].mean() / max(w[ok_w].mean(), 1e-9):.1f}x fewer evaluations on average")


def jump_family(args, base):
    """Ellipses a = 0.40, b in [0.06, 0.20], W_unr = 0.3: the true optimum and the designer along b."""
    weights = jm.Weights(unr=0.3)
    family = am.EllipseFamily(a=0.40, b=(0.06, 0.20))
    prob = base.replace(weights=weights)
    out = am.amortize(family, steps=args.steps, batch=args.batch, finetune_steps=args.finetune, seed=args.seed,
                      weights=weights)
    b = np.linspace(0.06, 0.20, 57)
    tasks = jm.Ellipse(np.full_like(b, 0.40), b)
    gts = truths(prob, tasks)
    d_true = np.array([g.design[:2] for g in gts])
    d_net = np.asarray(out.designer(tasks))[:, :2]
    gap = np.array([g.reward for g in gts]) - score(prob.replace(task=tasks), out.designer.box_action(tasks))
    gap = np.maximum(gap, 0.0)
    print("\n== a family whose optimum jumps: ellipses a = 0.40 m, b in [0.06, 0.20] m, W_unr = 0.3")
    print(f"{'b':>6} {'true L1':>8} {'true L2':>8} {'designer L1':>11} {'designer L2':>11} {'gap':>9}")
    for i in range(0, len(b), 4):
        print(f"{b[i]:>6.3f} {d_true[i, 0]:>8.4f} {d_true[i, 1]:>8.4f} {d_net[i, 0]:>11.4f} {d_net[i, 1]:>11.4f} "
              f"{gap[i]:>9.2e}")
    jump = int(np.argmax(np.abs(np.diff(d_true[:, 0]))))
    lo, hi = slice(0, jump + 1), slice(jump + 1, None)
    print(f"the optimum jumps between b = {b[jump]:.3f} and {b[jump + 1]:.3f} (L1 {d_true[jump, 0]:.3f} -> "
          f"{d_true[jump + 1, 0]:.3f}); designer gap for b <= {b[jump]:.3f}: median {np.median(gap[lo]):.1e}, "
          f"max {gap[lo].max():.1e}; for b >= {b[jump + 1]:.3f}: median {np.median(gap[hi]):.1e}, max {gap[hi].max():.1e}")
    return dict(b=b, true=d_true, net=d_net, gap=gap)


def figure(path, ell, jump):
    from jaxmorph._io import _plt, _save

    plt = _plt()
    fam, designer = ell["family"], ell["designer"].designer
    base = jm.problems.paper("ellipse")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, (label, lo, hi, fixed) in zip(axes[:2], (("a", *fam.a, 0.225), ("b", *fam.b, 0.40))):
        x = np.linspace(lo, hi, 101)
        xs = np.linspace(lo, hi, 15)
        mk = (lambda v: jm.Ellipse(v, np.full_like(v, fixed))) if label == "a" else (
            lambda v: jm.Ellipse(np.full_like(v, fixed), v))
        d = np.asarray(designer(mk(x)))
        t = np.array([g.design[:2] for g in truths(base, mk(xs))])
        for j, c in ((0, "C0"), (1, "C1")):
            ax.plot(x, d[:, j], c, label=f"designer L{j + 1}")
            ax.plot(xs, t[:, j], "o", color=c, mfc="none", label=f"optimum L{j + 1}")
        other = "b" if label == "a" else "a"
        ax.set(xlabel=f"{label} [m]  ({other} = {fixed} m)", ylabel="link length [m]",
               title=f"ellipse family, across {label}")
    axes[0].legend(fontsize=8)
    ax = axes[2]
    for j, c in ((0, "C0"), (1, "C1")):
        ax.plot(jump["b"], jump["net"][:, j], c, label=f"designer L{j + 1}")
        ax.plot(jump["b"], jump["true"][:, j], "o", color=c, mfc="none", ms=4, label=f"optimum L{j + 1}")
    ax.set(xlabel="b [m]  (a = 0.40 m, W_unr = 0.3)", ylabel="link length [m]", title="a family whose optimum jumps")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    print(f"figure: {path}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="50 tasks, 1500 + 500 steps (minutes on 2 cores)")
    p.add_argument("--families", nargs="+", default=["ellipse", "rectangle"], choices=sorted(FAMILIES))
    p.add_argument("--tasks", type=int, default=None, help="unseen tasks per family (default 200; 50 with --quick)")
    p.add_argument("--steps", type=int, default=None, help="designer's main steps (default 3000; 1500 with --quick)")
    p.add_argument("--finetune", type=int, default=None, help="fine-tuning steps (default 1000; 500 with --quick)")
    p.add_argument("--batch", type=int, default=256, help="tasks per designer step")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-ppo", action="store_true", help="leave contextual PPO out")
    p.add_argument("--figure", default=None, help="write the figure here (e.g. docs/figures/amortize.png)")
    args = p.parse_args(argv)
    q = args.quick
    args.tasks = args.tasks or (50 if q else 200)
    args.steps = args.steps or (1500 if q else 3000)
    args.finetune = (500 if q else 1000) if args.finetune is None else args.finetune

    base = jm.problems.paper("ellipse")  # the paper's box and r_hyb, N = 720; the task is replaced
    print(f"jaxmorph amortize benchmark (jax {jax.__version__}, device {jax.devices()[0].device_kind} "
          f"[{jax.devices()[0].platform}]){' --quick' if q else ''}")
    print(f"designer: {args.steps} steps x {args.batch} tasks + {args.finetune} fine-tuning steps x {4 * args.batch}, "
          "widths (64, 64), ordered space, float32; scored in float64")
    results = {}
    for name in args.families:
        results[name] = run_family(name, args, base)
        report(name, results[name], args)
    jump = jump_family(args, base)
    if args.figure and "ellipse" in results:
        figure(args.figure, results["ellipse"], jump)


if __name__ == "__main__":
    main()
