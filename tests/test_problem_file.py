"""Problem files (jaxmorph.problem_file) and `jaxmorph optimize PROBLEM.toml`.

* a file's problem against the same problem built in Python: equal pytrees and the same rewards,
  bit for bit, from one compiled function;
* every error names the file, the dotted key and the line: lines are those the test wrote the key
  on (found in the test's own text, or marked ``# @key`` there), never the locator's;
* degrees against pi computed here by Machin's formula in 80-digit decimals;
* the command in process: a row per seed, the ground truth and gaps; exit status 2 and one line for
  a malformed file.
"""

from __future__ import annotations

import math
import re
from decimal import Decimal, getcontext

import jax
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import cli, ground_truth, problem_file
from jaxmorph.problem_file import key_lines, loads

rewards = jax.jit(lambda prob, a: prob(a))  # one program per problem structure

FULL = """\
name = "shelf cell"
[task]
kind = "rectangle"
width = 0.30
height = 0.20
center = [0.25, 0.45]
[arm]
lengths = [[0.05, 0.60], [0.05, 0.60]]
base = [[-0.1, 0.1], 0.0]
base_angle = 0.1
offsets = [0.0, 0.05]
limits = [[-3.0, 3.0], "free"]
limits_unit = "rad"
radius = 0.02
branch = "best"
[scene]
clearance = 0.01
[[scene.obstacle]]
kind = "disc"
center = [0.45, 0.2]
radius = 0.05
[[scene.obstacle]]
kind = "polygon"
vertices = [[-0.3, 0.3], [-0.2, 0.3], [-0.2, 0.4]]
[[scene.obstacle]]
kind = "halfplane"
point = [0.0, -0.1]
normal = [0.0, 2.0]
[reward]
kind = "norm"
n_points = 120
temperature = 0.001
[reward.weights]
unr = 4.0
length = 0.25
"""


def full_in_python() -> jm.Problem:
    scene = jm.Scene((jm.Disc((0.45, 0.2), 0.05), jm.Polygon([(-0.3, 0.3), (-0.2, 0.3), (-0.2, 0.4)]),
                      jm.HalfPlane((0.0, -0.1), (0.0, 2.0))), clearance=0.01)
    space = jm.ArmSpace(lengths=((0.05, 0.60), (0.05, 0.60)), base=((-0.1, 0.1), 0.0), base_angle=0.1,
                        offsets=(0.0, 0.05), limits=((-3.0, 3.0), None), radius=0.02, scene=scene, branch="best")
    return jm.Problem(jm.Rectangle(0.30, 0.20, center=(0.25, 0.45)), space, kind="norm", n_points=120,
                      weights=jm.Weights(unr=4.0, length=0.25), temperature=0.001, name="shelf cell")


def line_of(text: str, line: str) -> int:
    """The line number of ``line`` in ``text``, which holds it once."""
    lines = text.splitlines()
    assert lines.count(line) == 1, line
    return lines.index(line) + 1


def same_problem(a: jm.Problem, b: jm.Problem, actions) -> None:
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for x, y in zip(la, lb):
        assert np.asarray(x).dtype == np.asarray(y).dtype and np.array_equal(np.asarray(x), np.asarray(y))
    ra, rb = np.asarray(rewards(a, actions)), np.asarray(rewards(b, actions))
    assert np.all(np.isfinite(ra)) and ra.tobytes() == rb.tobytes()


def test_a_file_is_the_problem_built_in_python_bit_for_bit():
    prob = loads(FULL, "full.toml")
    ref = full_in_python()
    assert prob.name == "shelf cell" and prob.space.free == ref.space.free == (0, 1, 2)
    actions = np.random.default_rng(0).uniform(-1, 1, (64, 3)).astype(np.float32)
    same_problem(prob, ref, actions)


def test_the_defaults_are_the_library_defaults():
    prob = loads('[task]\nkind = "ellipse"\na = 0.4\nb = 0.25\n')
    ref = jm.Problem(jm.Ellipse(0.4, 0.25), jm.ArmSpace())
    assert (prob.kind, prob.n_points, prob.temperature) == ("hybrid", 720, None)
    same_problem(prob, ref, np.random.default_rng(1).uniform(-1, 1, (16, 2)).astype(np.float32))


def test_load_reads_a_file_and_writes_nothing(tmp_path):
    path = tmp_path / "cell.toml"
    path.write_text(FULL)
    before = sorted(tmp_path.iterdir())
    prob = problem_file.load(path)
    assert sorted(tmp_path.iterdir()) == before
    assert jax.tree_util.tree_structure(prob) == jax.tree_util.tree_structure(full_in_python())
    with pytest.raises(OSError):
        problem_file.load(tmp_path / "absent.toml")
    (tmp_path / "bin.toml").write_bytes(b"name = '\xff'\n")
    with pytest.raises(ValueError, match=r"bin\.toml: not UTF-8"):
        problem_file.load(tmp_path / "bin.toml")


# ----------------------------------------------------------------------------------------------
# Degrees


def pi_decimal(digits: int = 80) -> Decimal:
    """pi by Machin's formula, 16 atan(1/5) - 4 atan(1/239), in ``digits``-digit decimals."""
    getcontext().prec = digits + 10

    def atan_inv(n: int) -> Decimal:
        x, total, k, term = Decimal(1) / n, Decimal(0), 0, Decimal(1) / n
        while term > Decimal(10) ** -(digits + 5):
            total += term / (2 * k + 1) * (-1) ** k
            k += 1
            term = x ** (2 * k + 1)
        return total

    return 16 * atan_inv(5) - 4 * atan_inv(239)


def nearest(degrees: float, pi: Decimal) -> float:
    """The float64 nearest to ``degrees pi / 180``: Decimal's correctly rounded value to 40 digits,
    then Python's correctly rounded conversion of that decimal string."""
    return float(str(Decimal(degrees) * pi / 180))


def test_degrees_convert_to_the_nearest_float64():
    pi = pi_decimal()
    assert str(pi).startswith("3.14159265358979323846264338327950288419716939937510")
    values = [k / 4 for k in range(-1440, 1441)] + [1e-300, 12345.678, -0.1, 33.3]
    for x in values:
        assert problem_file.radians(x) == nearest(x, pi), x
    assert problem_file.radians(180.0) == math.pi and problem_file.radians(-90.0) == -math.pi / 2
    # a plain x * pi / 180 is off by an ulp for some of these
    assert any(x * math.pi / 180 != nearest(x, pi) for x in values)


def test_degrees_apply_to_limits_base_angle_and_offsets_only():
    text = ('[task]\nkind = "circle"\nradius = 0.3\ncenter = [0.2, 0.1]\n[arm]\nlimits_unit = "deg"\n'
            'limits = [[-150, 150.5], [-180, 180]]\nbase_angle = [-30, 45]\noffsets = [10, [0, 90]]\n'
            'base = [0.1, 0.0]\nlengths = [[0.1, 0.5], 0.25]\n')
    space = loads(text).space
    pi = pi_decimal()
    r = [nearest(x, pi) for x in (-150, 150.5, -180, 180, -30, 45, 10, 0, 90)]
    assert space.limits.tolist() == [[r[0], r[1]], [r[2], r[3]]]
    assert space.limited == (True, False)  # [-180, 180] is a full turn: free
    assert space.low.tolist() == [0.1, 0.25, 0.1, 0.0, r[4], r[6], r[7]]
    assert space.high.tolist() == [0.5, 0.25, 0.1, 0.0, r[5], r[6], r[8]]


# ----------------------------------------------------------------------------------------------
# Where each key is


MARKED = """\
title = "a # not a comment [x]"  # @title
'quoted key' = 1  # @quoted key
[task]  # @task
kind = "points"  # @task.kind
xy = [  # @task.xy
  [0.1, 0.2],  # @task.xy[0]
  # a comment line inside the array
  [0.3,  # @task.xy[1]
   0.4],
]
note = \"\"\"a "multi-line"
string with = and [brackets] ""\"  # the key is on the line above
after = {x = 1, y = [2, 3]}  # @task.after
[ arm ]  # @arm
limits = [[-3.0, 3.0],  # @arm.limits
          "free"]  # @arm.limits[1]
[[scene.obstacle]]  # @scene.obstacle[0]
kind = "disc"  # @scene.obstacle[0].kind
[[scene.obstacle]]  # @scene.obstacle[1]
kind = "polygon"  # @scene.obstacle[1].kind
vertices = [[0, 0], [1, 0], [0, 1]]  # @scene.obstacle[1].vertices
[scene.obstacle.extra]  # @scene.obstacle[1].extra
depth = 2  # @scene.obstacle[1].extra.depth
"""


def test_key_lines_finds_every_key_on_the_line_it_is_written_on():
    marked = {m.group(1): i + 1 for i, ln in enumerate(MARKED.splitlines()) for m in re.finditer(r"# @(.+)$", ln)}
    found = key_lines(MARKED)
    assert {k: found.get(k) for k in marked} == marked
    assert found["arm.limits[0]"] == marked["arm.limits"] and found["task.after.y[1]"] == marked["task.after"]
    assert found["scene.obstacle"] == marked["scene.obstacle[0]"]
    assert found["task.note"] == line_of(MARKED, 'note = """a "multi-line"')


# ----------------------------------------------------------------------------------------------
# Errors: (line of FULL to change, its replacement, the key the message must name, a word of it)

ERRORS = [
    # unknown keys, with the allowed ones listed
    ('name = "shelf cell"', 'nmae = "shelf cell"', "nmae", "allowed: name, task, arm, scene, criteria, dynamics, reward"),
    ("width = 0.30", "widht = 0.30", "task.widht", "kind, width, height, center"),
    ("branch = \"best\"", "brunch = \"best\"", "arm.brunch", "limits_unit"),
    ("normal = [0.0, 2.0]", "norm = [0.0, 2.0]", "scene.obstacle[2].norm", "point, normal"),
    ("unr = 4.0", "unrr = 4.0", "reward.weights.unrr", "unr, inner, outer, length"),
    ('kind = "norm"', 'knd = "norm"', "reward.knd", "kind, terms, n_points, temperature, weights"),
    # wrong types
    ("width = 0.30", 'width = "0.30"', "task.width", "must be a number"),
    ("lengths = [[0.05, 0.60], [0.05, 0.60]]", "lengths = 0.3", "arm.lengths", "must be an array"),
    ("lengths = [[0.05, 0.60], [0.05, 0.60]]", "lengths = [[0.05, 0.60]]", "arm.lengths", "must have 2"),
    ("lengths = [[0.05, 0.60], [0.05, 0.60]]", "lengths = [[0.05, 0.60], [0.05, true]]", "arm.lengths[1][1]",
     "must be a number"),
    ('limits = [[-3.0, 3.0], "free"]', 'limits = [[-3.0, 3.0], "fre"]', "arm.limits[1]", '"free"'),
    ('limits = [[-3.0, 3.0], "free"]', 'limits = [[-3.0, 3.0, 1.0], "free"]', "arm.limits[0]", "[q_min, q_max]"),
    ('limits_unit = "rad"', 'limits_unit = "grad"', "arm.limits_unit", "rad, deg"),
    ("center = [0.45, 0.2]", "center = [0.45]", "scene.obstacle[0].center", "must have 2"),
    ("radius = 0.05", "radius = nan", "scene.obstacle[0].radius", "finite"),
    ("n_points = 120", "n_points = 120.5", "reward.n_points", "must be an integer"),
    ('kind = "disc"', 'kind = "post"', "scene.obstacle[0].kind", "disc, polygon, halfplane"),
    ('kind = "rectangle"', 'kind = "square"', "task.kind", "circle, ellipse, rectangle, points"),
    # the library's own checks, with the key and line added
    ("radius = 0.05", "radius = -0.05", "scene.obstacle[0].radius", "> 0"),
    ("vertices = [[-0.3, 0.3], [-0.2, 0.3], [-0.2, 0.4]]", "vertices = [[-0.3, 0.3], [-0.2, 0.3], [-0.1, 0.3]]",
     "scene.obstacle[1].vertices", "convex"),
    ("normal = [0.0, 2.0]", "normal = [0.0, 0.0]", "scene.obstacle[2].normal", "non-zero"),
    ("lengths = [[0.05, 0.60], [0.05, 0.60]]", "lengths = [[0.0, 0.60], [0.05, 0.60]]", "arm.lengths[0]", "1e-06"),
    ("height = 0.20", "height = 0.0", "task.height", "height must be finite and > 0"),
    ("height = 0.20", "height = 2e6", "task.height", "height must lie in"),
    ("clearance = 0.01", "clearance = -0.01", "scene.clearance", ">= 0"),
    ("radius = 0.02", "radius = -0.02", "arm.radius", ">= 0"),
    ('limits = [[-3.0, 3.0], "free"]', 'limits = [[3.0, -3.0], "free"]', "arm.limits[0]", "q_min must not exceed"),
    ('branch = "best"', 'branch = "sideways"', "arm.branch", "up, down, best"),
    ("temperature = 0.001", "temperature = 0", "reward.temperature", "> 0"),
    ("n_points = 120", "n_points = 0", "reward.n_points", ">= 1"),
    ("unr = 4.0", "unr = -4.0", "reward.weights.unr", ">= 0"),
    ('kind = "norm"', 'kind = "relativ"', "reward.kind", "hybrid, relative"),
]


@pytest.mark.parametrize("old, new, key, word", ERRORS, ids=[e[2] + ":" + e[1][:12] for e in ERRORS])
def test_each_error_names_the_file_the_key_and_its_line(old, new, key, word):
    assert FULL.count(old) == 1, old
    text = FULL.replace(old, new)
    line = line_of(text, new.splitlines()[0])
    with pytest.raises(ValueError) as exc:
        loads(text, "cell.toml")
    msg = str(exc.value)
    assert msg.startswith(f"cell.toml:{line}: {key}: "), msg
    assert word in msg and "\n" not in msg


def test_missing_keys_name_the_key_at_the_line_of_their_table():
    for old, key, header in [
        ("width = 0.30\n", "task.width", "[task]"),
        ('kind = "rectangle"\n', "task.kind", "[task]"),
        ("radius = 0.05\n", "scene.obstacle[0].radius", "[[scene.obstacle]]"),
        ("vertices = [[-0.3, 0.3], [-0.2, 0.3], [-0.2, 0.4]]\n", "scene.obstacle[1].vertices", "[[scene.obstacle]]"),
    ]:
        above = FULL[: FULL.index(old)].splitlines()  # the table's header is the last one above the key
        line = len(above) - above[::-1].index(header)
        with pytest.raises(ValueError) as exc:
            loads(FULL.replace(old, "", 1), "cell.toml")
        assert str(exc.value).startswith(f"cell.toml:{line}: {key}: missing"), str(exc.value)
    with pytest.raises(ValueError, match=r"^cell\.toml: task: missing table \[task\]"):
        loads('name = "x"\n', "cell.toml")


def test_more_errors_with_lines_the_test_wrote():
    points = '[task]\nkind = "points"\nxy = [\n  [0.1, 0.2],\n  [0.3, "y"],\n]\n[reward]\nn_points = 3\n'
    with pytest.raises(ValueError, match=r"^p\.toml:5: task\.xy\[1\]\[1\]: must be a number"):
        loads(points, "p.toml")
    with pytest.raises(ValueError, match=r"^p\.toml:8: reward\.n_points: 3 does not match the 2 points"):
        loads(points.replace('"y"', "0.4"), "p.toml")
    fixed = '[task]\nkind = "circle"\nradius = 0.3\n\n[arm]\nlengths = [0.3, 0.2]\n'
    with pytest.raises(ValueError, match=r"^f\.toml:5: arm: an ArmSpace needs at least one design variable"):
        loads(fixed, "f.toml")
    multi = '[task]\nkind = "circle"\nradius = 0.3\n[arm]\nlimits = [\n  "free",\n  [2.0, 1.0],\n]\n'
    with pytest.raises(ValueError, match=r"^m\.toml:7: arm\.limits\[1\]: q_min must not exceed q_max"):
        loads(multi, "m.toml")
    with pytest.raises(ValueError, match=r"^s\.toml:3: invalid TOML: .*line 3"):
        loads('[task]\nkind = "circle"\nradius = = 0.3\n', "s.toml")
    one = '[task]\nkind = "circle"\nradius = 0.3\n[scene.obstacle]\nkind = "disc"\n'
    with pytest.raises(ValueError, match=r"^o\.toml:4: scene\.obstacle: must be an array of tables"):
        loads(one, "o.toml")
    with pytest.raises(ValueError, match=r"^t\.toml:2: task: must be a table"):
        loads('name = "x"\ntask = 1\n', "t.toml")
    with pytest.raises(ValueError, match=r"^s\.toml:2: arm: must be a table"):
        loads('name = "x"\narm = 1\n[task]\nkind = "circle"\nradius = 0.3\n', "s.toml")


# ----------------------------------------------------------------------------------------------
# The command

CLI_FILE = """\
name = "post cell"
[task]
kind = "circle"
radius = 0.15
center = [0.30, 0.10]
[arm]
lengths = [[0.1, 0.5], 0.2]
limits = [[0.0, 2.5], "free"]
radius = 0.01
[[scene.obstacle]]
kind = "disc"
center = [0.05, 0.25]
radius = 0.05
[reward]
n_points = 120
"""


def test_optimize_a_file_prints_a_row_per_seed_the_ground_truth_and_gaps(tmp_path, capsys, monkeypatch):
    path = tmp_path / "cell.toml"
    path.write_text(CLI_FILE)
    argv = ["optimize", str(path), "--method", "random", "--seeds", "1", "2", "--budget", "64", "--no-cache"]
    assert cli.main(argv) == 0
    cap = capsys.readouterr()
    assert cap.err == ""
    out = cap.out
    prob = problem_file.load(path)
    gt = ground_truth.optimum(prob, x64=True)  # found earlier in this process: the command's
    m = re.search(r"^ground truth .*: L1=([0-9.]+) m  reward=([-0-9.]+)  coverage=([0-9.]+)$", out, re.M)
    assert m, out
    assert float(m.group(1)) == pytest.approx(gt.design[0], abs=1e-5)
    opt = float(m.group(2))
    assert opt == pytest.approx(gt.reward, abs=1e-6)
    header = next(ln for ln in out.splitlines() if ln.split()[:2] == ["seed", "L1"])
    assert header.split() == ["seed", "L1", "[m]", "reward", "gap", "coverage", "unreach", "limit", "collide"]
    rows = [ln.split() for ln in out.splitlines() if re.match(r"^\s+[12]\s", ln)]
    assert [r[0] for r in rows] == ["1", "2"]
    l1s = []
    for row in rows:
        l1, reward, gap, cov, *lost = (float(v.rstrip("*")) for v in row[1:])
        assert 0.1 <= l1 <= 0.5
        assert gap >= 0 and gap == pytest.approx(max(opt - reward, 0.0), rel=6e-3, abs=2e-6)  # printed as 1.23e-04
        assert cov + sum(lost) == pytest.approx(1.0, abs=2e-4)  # every sample feasible or lost to one cause
        l1s.append((l1, reward))
    # the printed rewards are the float64 rewards of the printed designs (L1 in action units: (L1 - 0.1) / 0.2 - 1);
    # the last action, L1 = 0.1, is scored here too for the poor ground truth below (one compile of score)
    actions = np.array([[gt.action[0]]] + [[(l1 - 0.1) / 0.2 - 1] for l1, _ in l1s] + [[-1.0]])
    scored = ground_truth.score(prob, actions)
    assert [r for _, r in l1s] == pytest.approx(scored[1:-1], abs=5e-4)
    assert "fixed: L2=0.2 m  base_x=0 m" in out and "*" not in out

    # a ground truth that a seed beats (here a poor one, at L1 = 0.1): gap 0, marked, with a note
    poor = gt._replace(action=np.array([-1.0]), reward=float(scored[-1]))
    monkeypatch.setattr(ground_truth, "optimum", lambda problem, x64: poor)
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    rows = [ln.split() for ln in out.splitlines() if re.match(r"^\s+[12]\s", ln)]
    assert [r[3] for r in rows] == ["0.00e+00*"] * 2
    assert "* scores above the ground truth" in out


def test_a_malformed_file_exits_2_with_one_line_and_nothing_on_stdout(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    bad = 'limits = [[2.5, 0.0], "free"]'
    text = CLI_FILE.replace('limits = [[0.0, 2.5], "free"]', bad)
    path.write_text(text)
    for argv, words in [
        (["optimize", str(path), "--seeds", "1"],
         [f"{path}:{line_of(text, bad)}: arm.limits[0]: q_min"]),
        (["optimize", str(tmp_path / "none.toml")], ["cannot read the problem file", "none.toml"]),
        (["optimize", str(path), "--problem", "ellipse"], ["not both", "bad.toml", "--problem ellipse"]),
    ]:
        with pytest.raises(SystemExit) as exc:
            cli.main(argv)
        assert exc.value.code == 2
        cap = capsys.readouterr()
        assert cap.out == ""
        err = cap.err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("jaxmorph: error: ") and all(w in err[0] for w in words), err


def test_show_draws_a_file_at_a_design_and_refuses_bad_ones(tmp_path, capsys):
    import matplotlib.image

    path = tmp_path / "cell.toml"
    path.write_text(CLI_FILE)
    out = tmp_path / "cell.png"
    # one value per design variable (here L1): the fixed entries come from the file
    assert cli.main(["show", str(path), "--design", "0.3", "--out", str(out), "--no-cache"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out}"
    img = matplotlib.image.imread(out)
    assert img.ndim == 3 and min(img.shape[:2]) >= 300
    for argv, word in [
        (["show", str(path), "--design", "0.3", "0.2"], "--design takes 1 value"),
        (["show", str(path), "--design", "x"], "--design must be numbers"),
        (["show", str(tmp_path / "none.toml")], "cannot read the problem file"),
    ]:
        with pytest.raises(SystemExit) as exc:
            cli.main(argv + ["--out", str(tmp_path / "never.png")])
        assert exc.value.code == 2
        cap = capsys.readouterr()
        assert cap.out == "" and word in cap.err, cap.err
    assert not (tmp_path / "never.png").exists()
