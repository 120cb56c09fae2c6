"""Contextual mode: one RL policy for a distribution of ellipses vs re-running CMA-ES per new task.

Run:  python benchmarks/contextual.py [--agent ppo] [--episodes 50000] [--pool 1024] [--tasks 20]
      [--seeds 1 2 3] [--spaces box ordered] [--cmaes-budget 720] [--cmaes-seeds 5]
      [--gt-resolution 201]

1. Train the agent (``jaxmorph.optimize(agent, problem, preset="paper")``: the paper's Table 5
   settings, with ``problem.task`` a pool of ``--pool``
   random ellipses, a in [0.30, 0.50], b in [0.15, 0.30]); every episode draws a pool task.
2. Draw ``--tasks`` unseen ellipses (another key) and find each one's optimum with
   ``jaxmorph.ground_truth.optimum`` (dense grid + zoom, on the paper's box).
3. Ask the trained policy for a design for each unseen task: 0 reward evaluations per new task
   (the training episodes, amortised over the tasks, are shown too).
4. For each unseen task, run CMA-ES (the paper's settings on the paper's box, ``--cmaes-seeds``
   seeds) and count the evaluations it needs to reach the policy's gap on that task.

Two action spaces for the policy (``--spaces``):

* ``box``: the paper's tanh box. The reward is symmetric in L1 <-> L2, so every task has two mirror
  optima, and a policy must pick the same mirror across the whole task distribution: a Gaussian
  policy whose mean is a smooth function of the context that picks L1 > L2 in one region of task
  space and L1 < L2 in another has a *seam* between them where it proposes L1 ~ L2, a poor design.
* ``ordered``: the same box with the symmetry quotiented out (``L_hi`` in [0.05, 0.60], ``L_lo`` in
  [0.05, L_hi]): one optimum per task, no seam. Same reward, same optimum value.

The paper's closed-form baselines (equal-dex, band-match; also 0 evaluations) are shown for scale.
The agent must accept a task pool and provide ``policy_action(params, context, config)`` in its
module (PPO does; SAC and DDPG when they do).
"""

from __future__ import annotations

import argparse
import importlib
import time
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

import jaxmorph as jm
from jaxmorph import contextual as cx
from jaxmorph.ground_truth import score
from jaxmorph.spaces import Space

A_RANGE = (0.30, 0.50)
B_RANGE = (0.15, 0.30)


@jm.struct.dataclass(eq=False)
class OrderedBox(Space):
    """The paper's box with L1 >= L2: ``L_hi = 0.05 + (u0 + 1)/2 * 0.55``,
    ``L_lo = 0.05 + (u1 + 1)/2 * (L_hi - 0.05)``, ``theta2 = (u2 + 1)/2 * pi``."""

    dim: ClassVar[int] = 3

    def to_design(self, action):
        a = self._check_action(action)
        hi = 0.05 + 0.5 * (a[..., 0] + 1.0) * 0.55
        lo = 0.05 + 0.5 * (a[..., 1] + 1.0) * (hi - 0.05)
        return jnp.stack([hi, lo, 0.5 * (a[..., 2] + 1.0) * jnp.pi], axis=-1)


def train_policy(method, base, space, pool, seeds, episodes, act_fn):
    """Train on the pool in ``space``; return (result, seconds, act(params, contexts) jitted)."""
    prob = base.replace(space=space, task=pool, name="ellipse-pool")
    t0 = time.perf_counter()
    res = jm.optimize(method, prob, seeds=seeds, budget=episodes)
    jax.block_until_ready(res.best_reward)
    return res, time.perf_counter() - t0, jax.jit(act_fn)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agent", default="ppo", help="RL method name (ppo; sac/ddpg if they support pools)")
    p.add_argument("--episodes", type=int, default=50000, help="training episodes per seed")
    p.add_argument("--pool", type=int, default=1024, help="training pool size")
    p.add_argument("--tasks", type=int, default=20, help="unseen tasks")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="training seeds")
    p.add_argument("--spaces", nargs="+", default=["box", "ordered"], choices=["box", "ordered"])
    p.add_argument("--cmaes-budget", type=int, default=720)
    p.add_argument("--cmaes-seeds", type=int, default=5)
    p.add_argument("--gt-resolution", type=int, default=201, help="first grid of ground_truth.optimum")
    args = p.parse_args(argv)

    base = jm.problems.paper("ellipse")
    module = importlib.import_module(f"jaxmorph.methods.{args.agent}")
    if not hasattr(module, "policy_action"):
        raise SystemExit(f"agent {args.agent!r} has no policy_action(params, context, config); cannot run contextual mode")
    method = jm.get_method(args.agent, preset="paper")  # the paper's Table 5 settings
    spaces = {"box": base.space, "ordered": OrderedBox()}

    pool = cx.random_ellipses(jax.random.PRNGKey(0), args.pool, A_RANGE, B_RANGE)
    unseen = cx.random_ellipses(jax.random.PRNGKey(12345), args.tasks, A_RANGE, B_RANGE)

    # ground truth on the paper's box (the ordered box has the same optimum value)
    t0 = time.perf_counter()
    opt = np.array([g.reward for g in cx.ground_truths(base, unseen, resolution=args.gt_resolution, x64=True)])
    t_gt = time.perf_counter() - t0

    # train one policy per space; score its designs on the unseen tasks
    runs = {}
    for name in args.spaces:
        res, t_train, act = train_policy(
            method, base, spaces[name], pool, args.seeds, args.episodes,
            lambda params, c: module.policy_action(params, c, method.config),
        )
        test_prob = base.replace(space=spaces[name], task=unseen)
        gaps = []
        for s in range(res.n_seeds):
            params = jax.tree_util.tree_map(lambda x: x[s], res.extras)
            a, _ = cx.evaluate_policy(lambda c: act(params, c), test_prob)
            gaps.append(opt - score(test_prob, a))  # float64, as the optimum: a gap is never negative
        one = unseen.context()[:1]
        jax.block_until_ready(act(params, one))
        t0 = time.perf_counter()
        for _ in range(100):
            jax.block_until_ready(act(params, one))
        runs[name] = dict(res=res, t_train=t_train, gaps=np.array(gaps), t_act=(time.perf_counter() - t0) / 100)

    heur = {k: opt - score(base.replace(task=unseen), a) for k, a in cx.heuristic_actions(base, unseen).items()}

    # CMA-ES per task on the paper's box; evaluations to reach each policy's (median) gap
    t0 = time.perf_counter()
    cma = [jm.optimize("cmaes", base.replace(task=cx.task_at(unseen, i)), seeds=range(args.cmaes_seeds),
                       budget=args.cmaes_budget) for i in range(args.tasks)]
    t_cma = time.perf_counter() - t0

    def cma_evals(targets):  # (T,) median over CMA-ES seeds; a seed that never gets there counts as inf
        ev = np.array([c.evals_to_gap(opt[i], float(max(targets[i], 1e-7))) for i, c in enumerate(cma)])
        return np.median(np.where(ev > 0, ev, np.inf), axis=1)

    for r in runs.values():
        r["cma"] = cma_evals(np.median(r["gaps"], axis=0))
    cma_gap = np.array([np.median(opt[i] - score(base.replace(task=cx.task_at(unseen, i)), c.best_action))
                        for i, c in enumerate(cma)])

    # report
    n_ep = next(iter(runs.values()))["res"].n_evals
    print(f"jaxmorph contextual benchmark  (jax {jax.__version__}, {jax.devices()[0].platform})")
    print(f"agent {args.agent}: {n_ep} training episodes x {len(args.seeds)} seed(s) {tuple(args.seeds)} on a pool of "
          f"{args.pool} ellipses a~U{A_RANGE}, b~U{B_RANGE}")
    print(f"config: {method.config}")
    for name, r in runs.items():
        print(f"  space {name!r}: trained in {r['t_train']:.1f} s (all seeds, incl. compile)")
    print(f"{args.tasks} unseen ellipses; optimum by jaxmorph.ground_truth.optimum (resolution {args.gt_resolution}, float64) in "
          f"{t_gt:.1f} s; CMA-ES: paper settings, {args.cmaes_seeds} seeds x {args.cmaes_budget} evaluations per task "
          f"({t_cma / args.tasks:.2f} s per task)")
    print()
    print("gap = optimum - reward (r_hyb, every returned design scored in float64). policy: median and max over training seeds, 0 evaluations per task. "
          "CMA-ES evals: evaluations until CMA-ES's best-so-far reaches that policy's median gap, median over CMA-ES seeds.")
    cols = "".join(f" | {'policy[' + n + ']':>13} {'max':>8} {'CMA-ES':>6}" for n in runs)
    hdr = f"{'task':>4} {'a':>6} {'b':>6} {'optimum':>9}{cols} | {'eq-dex':>6} {'band':>6} | {'CMA@B':>8}"
    print(hdr)
    print("-" * len(hdr))
    a, b = np.asarray(unseen.a), np.asarray(unseen.b)
    for i in range(args.tasks):
        row = f"{i:>4} {a[i]:>6.3f} {b[i]:>6.3f} {opt[i]:>9.6f}"
        for r in runs.values():
            ev = r["cma"][i]
            ev_s = f"{int(ev)}" if np.isfinite(ev) else f">{args.cmaes_budget}"
            row += f" | {np.median(r['gaps'][:, i]):>13.2e} {r['gaps'][:, i].max():>8.1e} {ev_s:>6}"
        row += f" | {heur['equal-dex'][i]:>6.3f} {heur['band-match'][i]:>6.3f} | {cma_gap[i]:>8.1e}"
        print(row)
    print("-" * len(hdr))
    for name, r in runs.items():
        g = r["gaps"]
        ev = r["cma"]
        med_ev = np.median(ev)
        print(f"policy[{name}]: gap median {np.median(g):.2e} (relative {np.median(g / opt):.2e}), max {g.max():.2e}; "
              f"{r['t_act'] * 1e6:.0f} us per design (compiled), 0 evaluations per new task")
        for s, seed in enumerate(args.seeds):
            print(f"    seed {seed}: gap median {np.median(g[s]):.2e}, max {g[s].max():.2e}, "
                  f"tasks within 1e-3: {int(np.sum(g[s] <= 1e-3))}/{args.tasks}")
        be = f"; {n_ep} training episodes break even after about {n_ep / med_ev:.0f} new tasks" if np.isfinite(med_ev) else ""
        print(f"    CMA-ES needs a median {med_ev:.0f} evaluations per task to reach this policy's gap "
              f"({int(np.sum(~np.isfinite(ev)))} task(s) not within {args.cmaes_budget}){be}")
    print(f"equal-dex gap median {np.median(heur['equal-dex']):.3f}, band-match {np.median(heur['band-match']):.3f} "
          "(0 evaluations); CMA-ES gap at its full budget: median "
          f"{np.median(cma_gap):.1e}, max {cma_gap.max():.1e}")


if __name__ == "__main__":
    main()
