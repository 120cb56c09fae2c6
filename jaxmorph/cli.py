"""The ``jaxmorph`` command.

``jaxmorph demo`` optimises the paper's ellipse with CMA-ES over five seeds in one compiled call
and prints each design beside the true optimum (dense grid) and the gap.
``jaxmorph optimize`` runs any method on any paper problem, or on the problem of a TOML problem
file (``jaxmorph optimize CELL.toml``, :mod:`jaxmorph.problem_file`); ``jaxmorph ground-truth`` prints the
optimum of the paper's ellipse and rectangle and the paper's two baselines for each.
``jaxmorph show CELL.toml`` draws a problem file's cell at a design (:func:`jaxmorph.show.draw`).
``jaxmorph reproduce --out DIR`` runs the paper's whole Results protocol and writes its tables,
figures and a summary to DIR. ``jaxmorph cache info`` / ``jaxmorph cache clear`` show and remove
JAX's compilation cache, which the commands that compute use by default (``--no-cache``: not).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import sys
import threading
import time
from pathlib import Path


def _die(msg: str) -> None:
    print(f"jaxmorph: error: {msg}", file=sys.stderr)
    raise SystemExit(2)


def _io_error(exc: OSError) -> str:
    """One line for a failed write or directory operation: the file and the cause."""
    where = f"{exc.filename!s}" if exc.filename else "a file"
    return f"cannot write {where}: {exc.strerror or exc}" + (" (the disk is full)" if exc.errno == 28 else "")


def _seeds(values):
    try:
        return tuple(int(v) for v in values)
    except ValueError:
        _die(f"--seeds must be integers, got {values!r}")


_CACHE_HELP = (
    "keep JAX's compiled executables in DIR (default: $JAXMORPH_CACHE_DIR, else $XDG_CACHE_HOME/jaxmorph, "
    "else ~/.cache/jaxmorph) so that the next run loads them instead of compiling (on by default)"
)


def _add_cache(p) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--cache", nargs="?", const="", default=None, metavar="DIR", help=_CACHE_HELP)
    g.add_argument("--no-cache", action="store_true", help="do not use JAX's persistent compilation cache")


_JAX_CACHE_OPTIONS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
                      "jax_persistent_cache_min_entry_size_bytes")


@contextlib.contextmanager
def _cache_scope(args):
    """JAX's compilation cache as the flags ask, for this command; JAX's settings are restored
    afterwards (``main`` may be called in process, e.g. by tests or a notebook)."""
    if not hasattr(args, "no_cache"):  # a command that compiles nothing
        yield
        return
    import jax

    from jaxmorph import cache

    before = {k: getattr(jax.config, k) for k in _JAX_CACHE_OPTIONS}
    before_store = cache._store
    try:
        if args.no_cache:
            cache.disable_cache()
        else:
            try:
                cache.enable_cache(args.cache or None)
            except (TypeError, ValueError) as exc:
                if args.cache is not None:
                    _die(f"--cache: {exc}")
                # the default location cannot be used (a read-only home): run without the cache
                print(f"jaxmorph: warning: running without the compilation cache: {exc}", file=sys.stderr)
                cache.disable_cache()
        yield
    finally:
        if before["jax_compilation_cache_dir"]:
            cache.enable_cache(before["jax_compilation_cache_dir"])
        else:
            cache.disable_cache()
        for k in _JAX_CACHE_OPTIONS[1:]:
            jax.config.update(k, before[k])
        cache._set_store(before_store)


def _count(n: int, one: str, many: str | None = None) -> str:
    return f"{n} {one if n == 1 else (many or one + 's')}"


def _size(n: int) -> str:
    return f"{n} bytes ({n / 2**20:.1f} MiB)"


def _print_cache_line() -> None:
    """A line on the compilation cache in use (none when it is off)."""
    import jax

    from jaxmorph import cache

    if jax.config.jax_compilation_cache_dir:
        info = cache.cache_info(jax.config.jax_compilation_cache_dir)
        print(f"compilation cache {info['dir']}: {_count(info['entries'], 'entry', 'entries')}, "
              f"{_count(info['programs'], 'program')}, {_count(info['optima'], 'optimum', 'optima')}, "
              f"{_size(info['bytes'])}")


def _cache_command(args) -> int:
    from jaxmorph import cache

    try:
        # the directory the commands use (not whatever JAX's own settings point at in this process)
        where = cache.default_dir() if args.dir is None else args.dir
        info = (cache.clear_cache if args.action == "clear" else cache.cache_info)(where)
    except (TypeError, ValueError) as exc:
        _die(f"--dir: {exc}")
    if args.action == "clear":
        print(f"removed {_count(info['entries'], 'entry', 'entries')}, {_count(info['programs'], 'program')} and "
              f"{_count(info['optima'], 'optimum', 'optima')} ({_size(info['bytes'])}) from {info['dir']}")
    else:
        print(f"location: {info['dir']}")
        print(f"entries:  {info['entries']}")
        print(f"programs: {info['programs']}")
        print(f"optima:   {info['optima']}")
        print(f"size:     {_size(info['bytes'])}")
    return 0


def _optimize(method: str, problem, seeds, budget, x64: bool, preset: str | None = None):
    """``method`` on ``problem`` over ``seeds`` in one compiled call: the result and its seconds.
    GREEDY is not scored (``Result.greedy_reward`` is NaN): the commands score the designs they
    print in float64 themselves, and the float32 score would compile the reward once more."""
    import jax

    import jaxmorph as jm
    from jaxmorph.methods import core, registry

    if method not in jm.available():
        _die(f"unknown method {method!r}; accepted: {', '.join(jm.available())}")
    t0 = time.perf_counter()
    try:
        with jax.enable_x64(x64):
            m = registry.get_method(method, preset=preset)
            res = core.solve_seeds(m, problem, core.keys_from_seeds(seeds), budget, score_greedy=False)
            jax.block_until_ready(res)
    except (ValueError, TypeError) as exc:
        _die(str(exc))
    return res, time.perf_counter() - t0


def _terms_and_rewards(problem, actions):
    from jaxmorph.reward import reward_from_terms

    terms = problem.terms(actions)
    return terms, reward_from_terms(terms, problem.kind)  # what problem(actions) computes


def _file_scores(problem, actions):
    """A problem file's terms (as a dict: a program's output the store can keep), rewards and
    designs at ``actions``, in one program."""
    terms, rewards = _terms_and_rewards(problem, actions)
    return terms._asdict(), rewards, problem.design(actions)


@functools.cache
def _file_scores_jit():
    """The jitted :func:`_file_scores`, made on first use (the module does not import jax)."""
    from jaxmorph.runtime import jit_for

    return jit_for(_file_scores)


def _timed_optimum(problem):
    """The float64 ground truth of ``problem`` and a note on where it came from."""
    from jaxmorph.ground_truth import optimum

    t0 = time.perf_counter()
    gt = optimum(problem, x64=True)
    how = {"stored": "stored with the package", "reused": "found earlier",
           "cached": "found by an earlier run, kept in the cache"}.get(gt.source,
                                                                                f"{time.perf_counter() - t0:.2f} s")
    return gt, how


def _footer() -> None:
    import jax

    print(f"jax {jax.__version__} on {jax.devices()[0].platform}")
    _print_cache_line()


def _run(method: str, problem_name: str, seeds, budget, x64: bool, preset: str | None = None) -> int:
    import jaxmorph as jm
    from jaxmorph.experiments import rescore_actions

    problem = jm.problems.paper(problem_name)
    res, t_run = _optimize(method, problem, seeds, budget, x64, preset)
    gt, how = _timed_optimum(problem)
    # Gaps in float64: the optimum and each returned action's reward (a float32 run's own reward
    # can sit an ulp above the float64 optimum, which would print as a negative gap).
    best = rescore_actions(problem_name, res.best_action)
    greedy = rescore_actions(problem_name, res.greedy_action)
    # the reference is the best value known: a design scoring above the optimum becomes it (Result.gap)
    reference = max([gt.reward] + [float(r) for r in (*best, *greedy) if r == r])
    label = method if preset is None else f"{method} (preset {preset!r})"
    print(f"{label} on the paper's {problem_name} ({problem.task!r}), reward {problem.kind!r}, "
          f"{len(seeds)} seeds x {res.n_evals} evaluations in one jit call "
          f"({'float64' if x64 else 'float32'}): {t_run:.2f} s (incl. compile)")
    print(f"true optimum (dense grid + zoom in float64, {gt.n_evals} evaluations, {how}): "
          f"L1={gt.design[0]:.5f} m  L2={gt.design[1]:.5f} m  reward={gt.reward:.6f}")
    print("rewards and gaps below: each returned design scored in float64")
    d = res.canonical_designs("best")
    print(f"{'seed':>6} {'L1 [m]':>9} {'L2 [m]':>9} {'BEST':>10} {'gap':>10} {'GREEDY':>10} {'gap':>10}")
    for i, s in enumerate(seeds):
        b, g = float(best[i]), float(greedy[i])
        print(f"{s:>6} {d[i, 0]:9.5f} {d[i, 1]:9.5f} {b:10.6f} {reference - b:10.2e} {g:10.6f} {reference - g:10.2e}")
    if reference > gt.reward:
        print(f"a returned design scores {reference - gt.reward:.1e} above the ground truth (a grid search that can "
              "miss a narrow optimum by its tolerance): the gaps are to that design")
    _footer()
    return 0


def _load_file(path: str):
    """The problem of a problem file, or exit 2 with one line naming the file (and key and line)."""
    from jaxmorph import problem_file

    try:
        return problem_file.load(path)
    except OSError as exc:
        _die(f"cannot read the problem file {path}: {exc.strerror or exc}")
    except ValueError as exc:
        _die(str(exc))


def _full_design(space, design):
    """``--design`` as a problem file's full design: its values for the design variables (the fixed
    entries from the space) or the whole design vector; ``None`` stays ``None``."""
    import numpy as np

    if design is None:
        return None
    try:
        values = np.array([float(v) for v in design])
    except ValueError:
        _die(f"--design must be numbers, got {design!r}")
    if values.shape == (space.dim,):
        full = np.asarray(space.low, np.float64).copy()
        full[list(space.free)] = values
        return full
    if values.shape != (len(space.low),):
        plural = "" if space.dim == 1 else "s"
        _die(f"--design takes {space.dim} value{plural} (the design variables) or {len(space.low)} "
             f"(the full design), got {len(values)}")
    return values


def _show(path: str, design, out) -> int:
    """``jaxmorph show``: draw the cell of a problem file at a design (default: its optimum)."""
    from jaxmorph import show

    problem = _load_file(path)
    design = _full_design(problem.space, design)
    out = Path(out) if out is not None else Path(path).with_suffix(".png")
    try:
        show.draw(problem, design, path=out)
    except ValueError as exc:
        _die(str(exc))
    except OSError as exc:
        _die(_io_error(exc))
    print(f"wrote {out}")
    return 0


def _export(path: str, design, fmt, out) -> int:
    """``jaxmorph export``: write a problem file's arm at a design as URDF or MJCF
    (:mod:`jaxmorph.export`; default design: the ground-truth optimum, <= 2 design variables)."""
    from jaxmorph import export, ground_truth

    suffixes = {".urdf": "urdf", ".xml": "mjcf", ".mjcf": "mjcf"}
    if fmt is None:
        fmt = suffixes.get(Path(out).suffix.lower(), "mjcf") if out is not None else "mjcf"
    problem = _load_file(path)
    space = problem.space
    if design is not None:
        design = _full_design(space, design)
    elif space.dim > 2:
        _die(f"without --design the export is of the ground-truth optimum, which needs at most 2 design variables; "
             f"this problem has {space.dim}: pass --design")
    else:
        design = ground_truth.optimum(problem, x64=True).design
    out = Path(out) if out is not None else Path(path).with_suffix(".urdf" if fmt == "urdf" else ".xml")
    try:
        getattr(export, fmt)(design, problem, path=out)
    except (ValueError, TypeError) as exc:
        _die(str(exc))
    except OSError as exc:
        _die(_io_error(exc))
    print(f"wrote {out} ({fmt.upper()}: " + " ".join(f"{v:.6g}" for v in design) + ")")
    return 0


def _front(path: str, objectives, method: str, seeds, budget, out, figure) -> int:
    """``jaxmorph front``: the Pareto front of a problem file's terms (:func:`jaxmorph.optimize_front`),
    every seed's non-dominated designs written as CSV, the first seed's front drawn."""
    import numpy as np

    from jaxmorph import pareto
    from jaxmorph._io import atomic_write
    from jaxmorph.methods.front import FRONT_METHODS, optimize_front

    if method not in FRONT_METHODS:
        _die(f"--method must be one of {', '.join(FRONT_METHODS)}, got {method!r}")
    pairs = []
    for item in objectives:
        name, _, sense = item.partition(":")
        if sense not in ("max", "min") or not name:
            _die(f"--objectives takes TERM:max or TERM:min, got {item!r}")
        pairs.append((name, sense))
    problem = _load_file(path)
    try:
        problem = problem.replace(objectives=pairs)
    except ValueError as exc:
        _die(f"--objectives: {exc}")
    if budget is not None and budget < 1:
        _die(f"--budget must be >= 1, got {budget}")
    t0 = time.perf_counter()
    try:
        res = optimize_front(method, problem, seeds=seeds, budget=budget)
    except ValueError as exc:
        _die(str(exc))
    elapsed = time.perf_counter() - t0
    space = problem.space
    names = [space.design_names[i] for i in space.free]
    print(f"{method} on {problem.name!r} ({path}): objectives " + ", ".join(f"{n} ({s})" for n, s in pairs)
          + f"; {len(seeds)} seeds x {res.n_evals} evaluations in one jit call: {elapsed:.2f} s (incl. compile)")
    print(f"hypervolume against the reference point {np.array2string(res.reference, precision=6)} (each objective's "
          "worst over the fronts, 10% of its range beyond)")
    lines = ["seed," + ",".join(names) + "," + ",".join(n for n, _ in pairs) + ",knee"]
    for s, front in zip(seeds, res.fronts):
        order = np.argsort(front.objectives[:, 0])
        for i in order:
            lines.append(f"{s}," + ",".join(f"{front.designs[i, j]:.10g}" for j in space.free) + ","
                         + ",".join(f"{v:.10g}" for v in front.objectives[i]) + f",{int(i == front.knee)}")
        k = front.knee
        print(f"seed {s}: {len(front.objectives)} points, hypervolume {front.hypervolume:.6g}; knee "
              + "  ".join(f"{n}={front.designs[k, j]:.5f}" for n, j in zip(names, space.free)) + "  "
              + "  ".join(f"{n}={v:.6g}" for (n, _), v in zip(pairs, front.objectives[k])))
    out = Path(out) if out is not None else Path(path).with_suffix(".front.csv")
    try:
        atomic_write(out, "\n".join(lines) + "\n")
        print(f"wrote {out}")
        if figure is not None:
            pareto.plot_front(res.fronts[0], problem, path=figure)
            print(f"wrote {figure}")
    except OSError as exc:
        _die(_io_error(exc))
    return 0


def _run_file(method: str, path: str, seeds, budget, x64: bool, preset: str | None = None) -> int:
    """``method`` on the problem of a problem file (:mod:`jaxmorph.problem_file`): per seed the BEST
    design, its float64 reward, coverage and the shares lost, and the gap to the ground truth when
    the problem has at most two design variables."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxmorph.cell import ArmSpace, CellTerms

    problem = _load_file(path)
    space: ArmSpace = problem.space
    res, t_run = _optimize(method, problem, seeds, budget, x64, preset)
    design_names = space.design_names
    units = ["m"] * (space.n + 2) + ["rad"] * (space.n + 1)
    label = method if preset is None else f"{method} (preset {preset!r})"
    print(f"{label} on {problem.name!r} ({path}): {problem.task!r}, reward {problem.kind!r}, "
          f"n_points {problem.n_points}; {len(seeds)} seeds x {res.n_evals} evaluations in one jit call "
          f"({'float64' if x64 else 'float32'}): {t_run:.2f} s (incl. compile)")
    fixed = [i for i in range(len(design_names)) if i not in space.free]
    if fixed:
        print("fixed: " + "  ".join(f"{design_names[i]}={space.low[i]:g} {units[i]}" for i in fixed))
    actions = np.asarray(res.best_action, np.float64)
    gt = None
    if len(space.effective_dims) <= 2:
        gt, how = _timed_optimum(problem)
        actions = np.concatenate([gt.action[None], actions])
    # one float64 program gives the terms and the rewards of the ground truth and every seed alike,
    # so their gaps are consistent (and the problem compiles once more, not twice)
    from jaxmorph import cache

    with jax.enable_x64(True):
        a = jnp.asarray(actions)
        terms, rewards, designs = cache.stored_call("file_scores", _file_scores_jit(), None, (problem, a))
        terms = CellTerms(**jax.tree_util.tree_map(np.asarray, terms))
        rewards = np.asarray(rewards, np.float64)
        designs = np.asarray(designs, np.float64)
    cols = [f"{design_names[i]} [{units[i]}]" for i in space.free]
    width = max(10, *(len(c) for c in cols))
    extra = [c.name for c in problem.criteria]
    if problem.dynamics is not None:
        extra += list(problem.dynamics.names(space.n_links))
    if gt is not None:
        opt = float(rewards[0])
        print(f"ground truth (dense grid + zoom in float64, {gt.n_evals} evaluations, {how}): "
              + "  ".join(f"{design_names[i]}={designs[0, i]:.5f} {units[i]}" for i in space.free)
              + f"  reward={opt:.6f}  coverage={terms.coverage[0]:.4f}")
        rewards, designs = rewards[1:], designs[1:]
        gt_extra = {e: terms.criteria[e][0] for e in extra}
        terms = jax.tree_util.tree_map(lambda x: x[1:], terms)
    else:
        print(f"no ground truth: the problem has {len(space.effective_dims)} design variables "
              "(the dense-grid ground truth takes at most 2)")
    print("each seed's BEST design, scored in float64; lost: the share of path samples unreachable, "
          "past a joint limit, colliding")
    head = f"{'seed':>6} " + " ".join(f"{c:>{width}}" for c in cols) + f" {'reward':>10}"
    head += f" {'gap':>9}" if gt is not None else ""
    print(head + f" {'coverage':>8} {'unreach':>8} {'limit':>8} {'collide':>8}")
    above = []
    for k, s in enumerate(seeds):
        row = f"{s:>6} " + " ".join(f"{designs[k, i]:>{width}.5f}" for i in space.free) + f" {rewards[k]:10.6f}"
        if gt is not None:
            gap = opt - float(rewards[k])
            if gap < 0:
                above.append((s, -gap))
            row += f" {max(gap, 0.0):9.2e}" + ("*" if gap < 0 else "")
        print(row + f" {terms.coverage[k]:8.4f} {terms.lost_unreachable[k]:8.4f} {terms.lost_joint_limit[k]:8.4f} "
              f"{terms.lost_collision[k]:8.4f}")
    if extra:
        print("and their further terms" + (" (the motor requirement: peak_torque_i [N m] and peak_speed_i [rad/s] of "
                                           "joint i; energy [J] per cycle)" if problem.dynamics is not None else ""))
        w = {e: max(9, len(e)) for e in extra}
        print(f"{'seed':>6} " + " ".join(f"{e:>{w[e]}}" for e in extra))
        rows = ([("truth", -1)] if gt is not None else []) + [(str(s), k) for k, s in enumerate(seeds)]
        for label, k in rows:
            vals = gt_extra if k < 0 else {e: terms.criteria[e][k] for e in extra}
            print(f"{label:>6} " + " ".join(f"{float(vals[e]):>{w[e]}.5g}" for e in extra))
    if above:
        print(f"* scores above the ground truth (by up to {max(g for _, g in above):.1e}), which is a grid search "
              "(401 x 401 cells, 4001 in 1-D, refined around its 8 best to 1e-10 in action units) that can miss a "
              "narrow optimum; its gap is shown as 0")
    _footer()
    return 0


def _ground_truth(args) -> int:
    from jaxmorph import experiments as ex

    print(f"{'task':<10} {'L1 [m]':>9} {'L2 [m]':>9} {'r_hyb':>10} {'equal-dex':>10} {'band-match':>10}")
    for name in ("ellipse", "rectangle"):
        g = ex.ground_truth(name, x64=args.x64)
        print(f"{name:<10} {g.design[0]:9.5f} {g.design[1]:9.5f} {g.reward:10.6f} "
              f"{g.equal_dex_reward:10.6f} {g.band_match_reward:10.6f}")
    return 0


def _reproduce(args) -> int:
    import numpy as np

    from jaxmorph import experiments as ex
    from jaxmorph import report

    out = Path(args.out)
    try:
        if out.exists() and not out.is_dir():
            _die(f"--out {str(out)!r} exists and is not a directory")
        if out.is_dir() and any(out.iterdir()) and not args.force:
            _die(f"--out {str(out)!r} exists and is not empty; pass --force to overwrite its files")
    except OSError as exc:  # e.g. a name longer than the filesystem allows
        _die(f"--out {str(out)!r}: {exc.strerror or exc}")
    seeds = _seeds(args.seeds) if args.seeds is not None else None
    overrides = {k: v for k, v in (("seeds", seeds), ("episodes", args.episodes)) if v is not None}
    if args.methods is not None:
        unknown = [m for m in args.methods if m not in ex.CIRCLE_METHODS + ex.SHAPE_METHODS]
        if unknown or len(set(args.methods)) != len(args.methods):
            _die(f"--methods: give distinct names of the protocol's methods ({', '.join(ex.CIRCLE_METHODS)}), "
                 f"got {args.methods}")
        overrides["circle_methods"] = tuple(m for m in ex.CIRCLE_METHODS if m in args.methods)
        overrides["shape_methods"] = tuple(m for m in ex.SHAPE_METHODS if m in args.methods)
    try:
        protocol = ex.quick(**overrides) if args.quick else ex.Protocol(**overrides)
    except (ValueError, TypeError) as exc:
        flag = "--episodes" if "episodes" in str(exc) else "--seeds" if "seed" in str(exc) else "reproduce"
        _die(f"{flag}: {exc}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _die(f"--out {str(out)!r}: cannot create the directory ({exc.strerror})")
    todo = ex.plan(protocol)
    print(f"jaxmorph reproduce ({protocol.label}): {len(protocol.tasks)} tasks, {len(todo)} runs, "
          f"seeds {list(protocol.seeds)}, {protocol.episodes} episodes, {ex.default_workers()} at a time; "
          f"writing to {out}", flush=True)
    t0 = time.perf_counter()
    truths, written = {}, []

    def on_truth(g):
        truths[g.task] = g
        report.write_ground_truth(out, truths)  # on disk before any run (atomic, rewritten per task)
        print(f"[ground truth] {g.task:<9} L1={g.design[0]:.5f} m  L2={g.design[1]:.5f} m  "
              f"{g.kind} reward {g.reward:.6f}  ({g.n_evals} evaluations, {g.seconds:.1f} s)", flush=True)

    def on_run(run, i, n):
        written.append(report.write_per_seed(out, run).name)
        opt = truths[run.task].reward
        gap, ggap = opt - run.best_reward64, opt - run.greedy_reward64
        print(f"[{i:>2}/{n}] {run.task:<9} {ex.label(run.method):<8} "
              f"{len(run.seeds)} seeds x {run.result.n_evals:>5} evals  {run.seconds:6.1f} s  "
              f"BEST gap median {float(np.median(gap)):.1e}  GREEDY gap median {float(np.median(ggap)):.1e}  "
              f"[{time.perf_counter() - t0:.0f} s]", flush=True)

    try:
        outcome = ex.run(protocol, on_truth=on_truth, on_run=on_run, progress=sys.stderr)
        t_fig = time.perf_counter()
        print("writing tables, figures and summary.md ...", flush=True)
        paths = report.write_all(out, outcome, command="jaxmorph reproduce " + " ".join(args.argv))
    except KeyboardInterrupt:
        print(f"jaxmorph: interrupted after {time.perf_counter() - t0:.1f} s; the {len(written)} finished runs' "
              f"per-seed CSVs{' and ground_truth.csv' if truths else ''} in {out} are complete", file=sys.stderr)
        return _interrupted()
    except OSError as exc:
        _die(f"{_io_error(exc)}; the {len(written)} finished runs' per-seed CSVs"
             f"{' and ground_truth.csv' if truths else ''} in {out} are complete")
    print(f"wrote {len(paths)} files to {out} (tables and figures {time.perf_counter() - t_fig:.1f} s)")
    print(f"wall time {outcome.wall_s:.1f} s for the {protocol.label} protocol "
          f"(jax {outcome.env['jax']} on {outcome.env['device']}; load {outcome.env['load']} at start, "
          f"{outcome.env['load_end']} at end)")
    print(f"summary: {out / report.SUMMARY}")
    _print_cache_line()
    return 0


_IN_PROCESS = threading.local()  # main(argv) called by a program, not from the command line


def _interrupted(code: int = 130) -> int:
    """After Ctrl-C (its message printed): on the command line, end the process at once with
    ``code``, without waiting for runs in flight (their results are not written; what is on disk
    is complete) and without the interpreter's exit handlers, JAX's among them, which print a
    traceback when a second Ctrl-C interrupts them. ``main(argv)`` called by a program returns
    ``code`` instead."""
    if getattr(_IN_PROCESS, "on", False):
        return code
    import os

    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit status 2."""

    def error(self, message):
        _die(f"{message} (see `{self.prog} --help`)")


def _reproduce_parser(sub):
    p = sub.add_parser(
        "reproduce",
        help="run the paper's Results protocol; write its tables, figures and summary.md to --out",
        description=(
            "Run the paper's Results protocol end to end: the circle phi benchmark (SAC, DDPG, PPO, the "
            "phi grid sweep, PSO, BO, CMA-ES, gradient ascent), the ellipse and the rectangle (SAC, DDPG, "
            "PPO, and CMA-ES, PSO, gradient ascent on the same budget of evaluations), the equal-dex and "
            "band-match baselines and the dense-grid ground truth (float64). Writes CSV tables, PNG "
            "figures and summary.md to --out; ground_truth.csv and each run's per-seed CSV are written "
            "as soon as they are known, atomically, so Ctrl-C keeps what finished (exit status 130)."
        ),
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created; must be empty unless --force)")
    p.add_argument("--quick", action="store_true",
                   help="reduced protocol for CI: seeds 1 2 and 512 episodes (unless --seeds/--episodes are given)")
    p.add_argument("--seeds", nargs="+", default=None, metavar="SEED", help="distinct integer seeds (default: 1 2 3 4 5)")
    p.add_argument("--episodes", type=int, default=None, metavar="N",
                   help="RL episodes per seed, also the evaluation budget of CMA-ES/PSO/gradient on the "
                        "ellipse and rectangle (default: 5000; at least 128)")
    p.add_argument("--methods", nargs="+", default=None, metavar="METHOD",
                   help="run only these of the protocol's methods, on each task that has them (default: all)")
    p.add_argument("--force", action="store_true", help="write into an existing non-empty --out directory")
    _add_cache(p)
    return p


def main(argv=None) -> int:
    parser = _Parser(prog="jaxmorph", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p_demo = sub.add_parser("demo", help="CMA-ES on the paper's ellipse, 5 seeds, with the gap to the true optimum")
    p_demo.add_argument("--x64", action="store_true", help="run the optimiser in float64 (the ground truth always is)")
    _add_cache(p_demo)

    p_opt = sub.add_parser("optimize", help="run one method on a paper problem or a problem file over several seeds")
    p_opt.add_argument("file", nargs="?", default=None, metavar="PROBLEM.toml",
                       help="a problem file (see docs/problem-files.md); instead of --problem")
    p_opt.add_argument("--method", default="cmaes", help="method name (see `jaxmorph methods`)")
    p_opt.add_argument("--problem", default=None, choices=("circle", "ellipse", "rectangle"),
                       help="one of the paper's problems (default: ellipse, unless a problem file is given)")
    p_opt.add_argument("--seeds", nargs="+", default=["1", "2", "3", "4", "5"], help="integer seeds")
    p_opt.add_argument("--budget", type=int, default=None, help="evaluations per seed (default: paper budget)")
    p_opt.add_argument("--x64", action="store_true", help="run the optimiser in float64 (the ground truth always is)")
    p_opt.add_argument("--preset", default=None, metavar="NAME",
                       help="start from a named config preset (SAC, DDPG, PPO: paper, sb3)")
    _add_cache(p_opt)

    p_show = sub.add_parser("show", help="draw a problem file's cell: obstacles, task, annulus, arm, sample status")
    p_show.add_argument("file", metavar="PROBLEM.toml", help="a problem file (see docs/problem-files.md)")
    p_show.add_argument("--design", nargs="+", default=None, metavar="X",
                        help="the design: one value per design variable, or the full 7-vector (L1 L2 base_x base_y "
                             "base_angle offset1 offset2); default: the ground-truth optimum (<= 2 design variables)")
    p_show.add_argument("--out", default=None, metavar="FILE.png", help="where to write the PNG (default: PROBLEM.png)")
    _add_cache(p_show)

    p_export = sub.add_parser("export", help="write a problem file's arm at a design as URDF or MJCF (with its cell)")
    p_export.add_argument("file", metavar="PROBLEM.toml", help="a problem file (see docs/problem-files.md)")
    p_export.add_argument("--design", nargs="+", default=None, metavar="X",
                          help="the design, as for `jaxmorph show`: one value per design variable, or the full "
                               "7-vector; default: the ground-truth optimum (<= 2 design variables)")
    p_export.add_argument("--format", default=None, choices=("urdf", "mjcf"),
                          help="urdf or mjcf (default: from the --out suffix, .urdf or .xml; else mjcf)")
    p_export.add_argument("--out", default=None, metavar="FILE", help="where to write (default: PROBLEM.xml / .urdf)")
    _add_cache(p_export)

    p_front = sub.add_parser("front", help="the Pareto front of a problem file's terms (NSGA-II or Chebyshev batch)")
    p_front.add_argument("file", metavar="PROBLEM.toml", help="a problem file (see docs/problem-files.md)")
    p_front.add_argument("--objectives", nargs="+", required=True, metavar="TERM:SENSE",
                         help="two or three of the problem's terms, each TERM:max or TERM:min (e.g. w_bar:max r_max:min)")
    p_front.add_argument("--method", default="nsga2", help="nsga2 (default) or chebyshev")
    p_front.add_argument("--seeds", nargs="+", default=["1"], help="integer seeds")
    p_front.add_argument("--budget", type=int, default=None, help="evaluations per seed (default 2000)")
    p_front.add_argument("--out", default=None, metavar="FILE.csv", help="the fronts as CSV (default: PROBLEM.front.csv)")
    p_front.add_argument("--figure", default=None, metavar="FILE.png", help="draw the first seed's front here")
    _add_cache(p_front)

    sub.add_parser("methods", help="list the available methods")

    p_gt = sub.add_parser("ground-truth", help="true optima and the paper's baselines for ellipse and rectangle")
    p_gt.add_argument("--x64", action="store_true", help="evaluate the optimum and the baselines in float64")
    _add_cache(p_gt)

    _reproduce_parser(sub)

    p_cache = sub.add_parser("cache", help="show (info) or remove (clear) JAX's compilation cache of jaxmorph")
    p_cache.add_argument("action", choices=("info", "clear"),
                         help="info: location, entries, programs, optima and size; clear: remove them "
                              "(and the directory if empty)")
    p_cache.add_argument("--dir", default=None, metavar="DIR",
                         help="the cache directory (default: $JAXMORPH_CACHE_DIR, else $XDG_CACHE_HOME/jaxmorph, "
                              "else ~/.cache/jaxmorph)")

    _IN_PROCESS.on = argv is not None
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        _die(f"unrecognized option {argv[0]!r}: the command comes first ({', '.join(sub.choices)}; "
             "see `jaxmorph --help`)")
    args = parser.parse_args(argv)
    try:
        with _cache_scope(args):
            rc = _command(args, argv)
        if not _IN_PROCESS.on:
            sys.stdout.flush()  # here, so that a reader gone away is met below rather than at exit
        return rc
    except KeyboardInterrupt:
        print("jaxmorph: interrupted", file=sys.stderr)
        return _interrupted()
    except BrokenPipeError:  # the reader went away (``jaxmorph optimize | head -3``): stop quietly
        if _IN_PROCESS.on:
            raise
        # what Python's docs advise: point stdout at devnull so that the exit's flush does not fail too
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


def _command(args, argv) -> int:
    if args.command == "cache":
        return _cache_command(args)
    if args.command == "reproduce":
        args.argv = argv[1:]
        return _reproduce(args)
    if args.command == "demo":
        return _run("cmaes", "ellipse", (1, 2, 3, 4, 5), None, args.x64)
    if args.command == "optimize":
        if args.budget is not None and args.budget < 1:
            _die(f"--budget must be >= 1, got {args.budget}")
        if args.file is not None and args.problem is not None:
            _die(f"give a problem file or --problem, not both (got {args.file!r} and --problem {args.problem})")
        if args.file is not None:
            return _run_file(args.method, args.file, _seeds(args.seeds), args.budget, args.x64, args.preset)
        return _run(args.method, args.problem or "ellipse", _seeds(args.seeds), args.budget, args.x64, args.preset)
    if args.command == "show":
        return _show(args.file, args.design, args.out)
    if args.command == "export":
        return _export(args.file, args.design, args.format, args.out)
    if args.command == "front":
        return _front(args.file, args.objectives, args.method, _seeds(args.seeds), args.budget, args.out, args.figure)
    if args.command == "methods":
        import jaxmorph as jm

        print("\n".join(jm.available()))
        return 0
    return _ground_truth(args)


def _exit_code(code) -> int:
    """What ``SystemExit(code)`` exits with (a message is printed to stderr, then 1)."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def console_main() -> None:
    """The ``jaxmorph`` command: :func:`main`, then the process ends at once.

    A finished JAX process spends 0.15-0.25 s in Python's and XLA's teardown (every module, the
    compiled programs, the thread pools) before it exits; the command has written everything by
    then (its files atomically, JAX's cache entries when each program compiled), so it waits for
    JAX's pending effects, flushes its output and leaves with ``os._exit``. An uncaught exception,
    and a process of a multi-host JAX job, exit the usual way."""
    try:
        code = _exit_code(main())
    except SystemExit as exc:
        code = _exit_code(exc.code)
    if "jax" in sys.modules:
        import jax

        if jax.distributed.is_initialized():
            raise SystemExit(code)
        jax.effects_barrier()
    import logging

    logging.shutdown()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (BrokenPipeError, ValueError):  # a closed pipe or stream: nothing more can be written
        code = code or 1
    os._exit(code)


if __name__ == "__main__":
    console_main()
