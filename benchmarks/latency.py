"""Time to first result: whole processes, from start to exit, as a new user runs them.

Run:  python benchmarks/latency.py [--repeats 3] [--methods cmaes random ...] [--no-peers]

Side by side, in one run (each row ``--repeats`` fresh processes; minimum and median in seconds):

* ``import jax`` and one array op: the floor no JAX program can beat;
* ``import jaxmorph``;
* ``jaxmorph optimize --method M --problem ellipse --seeds 1`` for each method, **cold** (a new,
  empty compilation cache directory) and **warm** (a second process on the directory the cold one
  filled), with the method's default budget;
* the peer a user would pick, as a script of its own on a NumPy reward (no JAX): pycma for CMA-ES
  with our popsize, step size, bounds and budget; Stable-Baselines3 for SAC/DDPG/PPO with our
  hyperparameters, networks and episodes (skipped when the peer is not installed).

Then one more cold process per method and a warm one after it, instrumented, show where their time
goes: interpreter and ``import jax``, ``import jaxmorph``, tracing, lowering and XLA's compile of
each program (from ``jax.monitoring``; in a warm process the program comes from the program store
and the compile is a load from JAX's cache), running, the ground truth and the float64
re-scoring, and the rest (argument parsing, printing). The columns ``cold-jax`` and ``warm-jax``
are the margins over the floor, timed again beside each method's processes (the fastest of its
``--repeats`` floor processes), so that a slow spell of the machine does not bias them.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
FLOOR = "import jax, jax.numpy as jnp; jnp.zeros(1).block_until_ready()"

PYCMA = r"""
import sys, json, warnings
import numpy as np
import cma
sys.path.insert(0, sys.argv[2])
from _numpy_reward import numpy_r_hyb
d = np.load(sys.argv[1])
cfg = json.loads(sys.argv[3])
low, high = d["low"], d["high"]
es = cma.CMAEvolutionStrategy(np.zeros(3), cfg["sigma0"], dict(popsize=cfg["popsize"], bounds=[-1, 1], seed=2,
                              verbose=-9, maxfevals=cfg["budget"]))
best = -np.inf
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    while not es.stop():
        x = np.asarray(es.ask())
        r = numpy_r_hyb(low + (x + 1) / 2 * (high - low), d["pts"], d["band"])
        es.tell(list(x), list(-r))
        best = max(best, float(r.max()))
print(json.dumps({"best": best, "evals": es.countevals}))
"""

SB3 = r"""
import sys, json
import numpy as np
import gymnasium as gym
import torch
from stable_baselines3 import DDPG, PPO, SAC
from stable_baselines3.common.noise import NormalActionNoise
sys.path.insert(0, sys.argv[2])
from _numpy_reward import numpy_r_hyb
d = np.load(sys.argv[1])
agent, c = sys.argv[3], json.loads(sys.argv[4])
low, high, ctx = d["low"], d["high"], d["ctx"].astype(np.float32)
squash = agent == "ppo"  # ours squashes PPO's Gaussian with tanh; SAC/DDPG act in [-1, 1]
best = [-np.inf]

class OneStep(gym.Env):
    observation_space = gym.spaces.Box(-np.inf, np.inf, ctx.shape, np.float32)
    action_space = gym.spaces.Box(-10.0 if squash else -1.0, 10.0 if squash else 1.0, (3,), np.float32)
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return ctx, {}
    def step(self, action):
        a = np.tanh(action) if squash else np.asarray(action, np.float64)
        r = float(numpy_r_hyb((low + (a + 1) / 2 * (high - low))[None], d["pts"], d["band"])[0])
        best[0] = max(best[0], r)
        return ctx, r, True, False, {}

env, w = OneStep(), list(c["widths"])
if agent == "sac":
    m = SAC("MlpPolicy", env, learning_rate=c["lr"], buffer_size=c["buffer_size"], learning_starts=c["learning_starts"],
            batch_size=c["batch_size"], train_freq=1, gradient_steps=c["updates_per_step"], ent_coef=c["alpha"],
            policy_kwargs=dict(net_arch=w), seed=1, device="cpu")
elif agent == "ddpg":
    m = DDPG("MlpPolicy", env, learning_rate=c["lr"], buffer_size=c["buffer_size"], learning_starts=c["learning_starts"],
             batch_size=c["batch_size"], train_freq=1, gradient_steps=c["updates_per_step"],
             action_noise=NormalActionNoise(np.zeros(3), c["noise_std"] * np.ones(3)),
             policy_kwargs=dict(net_arch=w), seed=1, device="cpu")
else:
    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[c["activation"]]
    m = PPO("MlpPolicy", env, learning_rate=c["lr"], n_steps=c["rollout"], batch_size=c["minibatch_size"],
            n_epochs=c["epochs"], clip_range=c["clip_eps"], ent_coef=c["ent_coef"], vf_coef=c["vf_coef"],
            max_grad_norm=1e12, policy_kwargs=dict(net_arch=dict(pi=w, vf=w), activation_fn=act,
            log_std_init=c["log_std_init"]), seed=1, device="cpu")
m.learn(total_timesteps=c["episodes"])
print(json.dumps({"best": best[0]}))
"""

# One cold `jaxmorph optimize`, instrumented: where its time goes.
PROFILE = r"""
import time
T0 = time.perf_counter()
import contextlib, io, json, sys
import jax, jax.numpy as jnp
jnp.zeros(1).block_until_ready()
T1 = time.perf_counter()
import jaxmorph as jm
from jaxmorph import cli, ground_truth
from jaxmorph.methods import core
T2 = time.perf_counter()
parts = {"trace": {}, "lower": {}, "compile": {}}  # per program (jit's function name)
EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "trace",
          "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
          "/jax/core/compile/backend_compile_duration": "compile"}
def listen(event, duration, fun_name=None, **kw):
    if event in EVENTS:
        d = parts[EVENTS[event]]
        fun_name = fun_name[4:-1] if fun_name and fun_name.startswith("jit(") else fun_name
        d[fun_name] = d.get(fun_name, 0.0) + duration
jax.monitoring.register_event_duration_secs_listener(listen)
spent = {}
def timed(name, fn):
    def wrapper(*a, **k):
        t0 = time.perf_counter()
        try:
            return jax.block_until_ready(fn(*a, **k))
        finally:
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0
    return wrapper
core.solve_seeds = timed("optimize", core.solve_seeds)  # what the command calls
ground_truth.optimum = timed("ground truth", ground_truth.optimum)
ground_truth.score = timed("re-scoring", ground_truth.score)
with contextlib.redirect_stdout(io.StringIO()):
    rc = cli.main(sys.argv[1:])
T3 = time.perf_counter()
print(json.dumps({"rc": rc, "import_jax": T1 - T0, "import_jaxmorph": T2 - T1, "main": T3 - T2,
                  "spent": spent, **parts}))
"""


def timed_process(cmd, env=None) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    return dt, p


def stats(xs) -> tuple[float, float]:
    return min(xs), statistics.median(xs)


def peer_data(path: Path) -> None:
    """The paper ellipse's samples, band, tanh box and context in a file the peer scripts read."""
    import jax

    import jaxmorph as jm

    with jax.enable_x64(True):
        p = jm.problems.paper("ellipse")
        np.savez(path, pts=np.asarray(p.task.sample(p.n_points), np.float64),
                 band=np.asarray([float(v) for v in p.task.band()]), low=np.asarray(p.space.low, np.float64),
                 high=np.asarray(p.space.high, np.float64), ctx=np.asarray(p.task.context(), np.float64))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="processes per row (default 3)")
    ap.add_argument("--methods", nargs="+", default=None, help="methods (default: every built-in one)")
    ap.add_argument("--no-peers", action="store_true", help="skip the pycma and Stable-Baselines3 scripts")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")

    sys.path.insert(0, str(HERE))
    import _common
    import jaxmorph as jm
    from jaxmorph.methods import registry

    methods = args.methods or list(registry.available())
    py = sys.executable
    env = {k: v for k, v in os.environ.items() if k not in ("JAXMORPH_CACHE_DIR", "JAX_COMPILATION_CACHE_DIR")}
    print(_common.header(peers=() if args.no_peers else ("cma", "stable-baselines3", "torch")))
    print(f"each row: {args.repeats} fresh processes, start to exit; min / median in seconds\n")

    floor = stats([timed_process([py, "-c", FLOOR], env)[0] for _ in range(args.repeats)])
    imp = stats([timed_process([py, "-c", "import jaxmorph"], env)[0] for _ in range(args.repeats)])
    print(f"{'import jax + one array op':<34} {floor[0]:6.2f} / {floor[1]:6.2f}")
    print(f"{'import jaxmorph':<34} {imp[0]:6.2f} / {imp[1]:6.2f}   ({imp[0] - floor[0]:+.2f} s against the first row)")

    tmp = Path(tempfile.mkdtemp(prefix="jaxmorph-latency-"))
    data = tmp / "ellipse.npz"
    peer_data(data)
    print(f"\n{'jaxmorph optimize --problem ellipse --seeds 1':<46} {'cold':>14} {'warm':>14} "
          f"{'cold-jax':>9} {'warm-jax':>9}   peer script (same settings)")
    for m in methods:
        cold, warm, row_floor = [], [], []
        for r in range(args.repeats):
            cache = tmp / f"{m}-{r}"
            cmd = [py, "-m", "jaxmorph.cli", "optimize", "--method", m, "--problem", "ellipse", "--seeds", "1",
                   "--cache", str(cache)]
            row_floor.append(timed_process([py, "-c", FLOOR], env)[0])  # the floor beside each pair: the
            cold.append(timed_process(cmd, env)[0])                      # machine's speed drifts
            warm.append(timed_process(cmd, env)[0])
        c, w, f = stats(cold), stats(warm), min(row_floor)
        peer = "-" if args.no_peers else peer_row(m, py, data, args.repeats, env)
        print(f"{'  --method ' + m:<46} {c[0]:6.2f} / {c[1]:5.2f} {w[0]:6.2f} / {w[1]:5.2f} "
              f"{c[0] - f:+9.2f} {w[0] - f:+9.2f}   {peer}", flush=True)

    cols = ("jax", "jaxmorph", "trace", "lower", "compile", "run", "truth", "rescore", "rest", "total")
    for label in ("cold", "warm"):
        print(f"\nwhere a {label} process's time goes (one instrumented process per method; seconds):")
        print("(trace, lower, compile: the method's program, traced or loaded from the program store; truth and "
              "rescore: the whole calls, compiles included; rest: interpreter start and exit, parsing, printing)")
        print(f"{'method':<10}" + "".join(f"{c:>9}" for c in cols)
              + (f"{'HLO ops':>9}   programs compiled (XLA seconds)" if label == "cold" else
                 "   programs loaded from JAX's cache (seconds)"))
        for m in methods:
            cmd = [py, "-c", PROFILE, "optimize", "--method", m, "--problem", "ellipse", "--seeds", "1",
                   "--cache", str(tmp / f"{m}-profile")]  # the cold process fills it, the warm one reads it
            total, p = timed_process(cmd, env)
            d = json.loads(p.stdout.strip().splitlines()[-1])
            sp = d["spent"]
            # the seeds' run: "solve_seeds" through the program store, "_solve_seeds" through jax.jit
            t, lo, co = (sum(d[k].get(n, 0.0) for n in ("solve_seeds", "_solve_seeds")) for k in ("trace", "lower", "compile"))
            parts = [d["import_jax"], d["import_jaxmorph"], t, lo, co, max(sp.get("optimize", 0.0) - t - lo - co, 0.0),
                     sp.get("ground truth", 0.0), sp.get("re-scoring", 0.0)]
            rest = total - sum(parts)
            progs = ", ".join(f"{k} {v:.2f}" for k, v in sorted(d["compile"].items(), key=lambda kv: -kv[1]))
            ops = f"{hlo_ops(m):>9}" if label == "cold" else ""
            print(f"{m:<10}" + "".join(f"{v:9.2f}" for v in parts + [rest, total]) + f"{ops}   {progs}", flush=True)
    print(f"jax {_common.version('jax')}, jaxmorph from {Path(jm.__file__).parent}")


def hlo_ops(method: str) -> int:
    """Operations in the lowered (StableHLO) program of ``method`` on the paper's ellipse, 1 seed,
    default budget: the size of what XLA compiles."""
    import jaxmorph as jm
    from jaxmorph.methods import core, registry

    m = registry.get_method(method)
    n_steps = core.n_steps_for_budget(m, None, n_seeds=1)
    text = core._solve_jit_for(m).lower(m, n_steps, jm.problems.paper("ellipse"), core.keys_from_seeds((1,))).as_text()
    return sum(" = stablehlo." in line or " = \"stablehlo." in line for line in text.splitlines())


def peer_row(method, py, data, repeats, env) -> str:
    from jaxmorph.methods import registry

    cfg = registry.get_method(method).config
    if method == "cmaes":
        if _version("cma") is None:
            return "pycma not installed"
        c = dict(popsize=cfg.popsize, sigma0=2 * cfg.sigma_init, budget=cfg.popsize * cfg.generations)
        cmd = [py, "-c", PYCMA, str(data), str(HERE), json.dumps(c)]
        label = f"pycma {_version('cma')}"
    elif method in ("sac", "ddpg", "ppo"):
        if _version("stable-baselines3") is None:
            return "stable-baselines3 not installed"
        c = {k: getattr(cfg, k) for k in type(cfg).__dataclass_fields__}
        c["widths"] = list(c["widths"])
        c["max_grad_norm"] = None
        cmd = [py, "-c", SB3, str(data), str(HERE), method, json.dumps(c)]
        label = f"SB3 {_version('stable-baselines3')}"
    else:
        return ""
    t = stats([timed_process(cmd, env)[0] for _ in range(repeats)])
    return f"{label}: {t[0]:.2f} / {t[1]:.2f}"


def _version(pkg):
    import importlib.metadata

    try:
        return importlib.metadata.version(pkg)
    except importlib.metadata.PackageNotFoundError:
        return None


if __name__ == "__main__":
    main()
