"""Every code block of README.md and docs/*.md runs, so that none can go stale.

* ```python blocks of a file run in order in one namespace, fresh for the file.
* Shell blocks (```bash, ```sh, ```console) hold one command per line (`#` starts a comment, `&&`
  chains commands):

  - `jaxmorph ...` runs in-process through :func:`jaxmorph.cli.main` and must exit with status 0,
    except `jaxmorph reproduce` (minutes), whose command line is only parsed by the command's own
    argument parser;
  - `python benchmarks/NAME.py ...` is parsed by the script's own argument parser (the script's
    imports run; the benchmark does not);
  - `pip install -e .` or `pip install -e ".[EXTRAS]"`: every extra it names exists in
    pyproject.toml;
  - `python -m pytest ...` runs this suite, so the line must be one that .ci/run runs verbatim;
  - any other command fails: a documented command this test cannot check is not allowed.

* Inline code in the text that is a command (`jaxmorph ...`, `python benchmarks/...`) is parsed the
  same way, without running.
* Any other fenced block (no language, or another one) fails: every block is something that runs.

The files run in two worker processes of about equal cost, each file in a fresh namespace; a file
that sets JAX's process-wide state before JAX starts its backend (the CPU device count, the
compilation cache) runs in a process of its own. HOME is a temporary directory, so that nothing is
written to the user's cache.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import runpy
import shlex
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ["README.md"] + sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))
# Files that configure JAX before its backend starts: each runs in a process of its own.
OWN_PROCESS = ("docs/sharding.md", "docs/cache.md")
# The other files run in two worker processes of about equal cost (each file's blocks in order in
# one of them), so that the two pytest-xdist workers can share the work: these, and the rest.
FIRST_HALF = ("docs/problem-files.md", "docs/nlink.md", "docs/rl.md", "docs/amortize.md", "docs/fronts.md")
PYTHON = ("python",)
SHELL = ("bash", "sh", "console")
FENCE = re.compile(r"^```([A-Za-z0-9_+-]*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)
INLINE = re.compile(r"(?<!`)`((?:jaxmorph |python benchmarks/)[^`]*)`(?!`)")


# ------------------------------------------------------------------------------------------------
# Reading the files (shared by the tests and the worker).
# ------------------------------------------------------------------------------------------------


def blocks(path: str) -> list[tuple[str, int, str]]:
    """``(language, line of the opening fence, code)`` of every fenced block of ``path``."""
    text = (ROOT / path).read_text()
    return [(m.group(1), text.count("\n", 0, m.start()) + 1, m.group(2)) for m in FENCE.finditer(text)]


def inline_commands(path: str) -> list[tuple[int, str]]:
    """``(line, command)`` of every inline code span outside fenced blocks that is a command."""
    text = FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), (ROOT / path).read_text())
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in INLINE.finditer(text)]


def shell_commands(code: str) -> list[list[str]]:
    """The shell lines of a block: each a list of commands (argv lists) chained by ``&&``."""
    lines = []
    for line in code.replace("\\\n", " ").splitlines():
        argv = shlex.split(line, comments=True)
        if not argv:
            continue
        chain, cmd = [], []
        for tok in argv:
            if tok == "&&":
                chain.append(cmd)
                cmd = []
            else:
                cmd.append(tok)
        chain.append(cmd)
        lines.append((line.split(" #")[0].strip(), chain))
    return lines


def ci_lines() -> set[str]:
    return {ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()}


# ------------------------------------------------------------------------------------------------
# The worker: runs the blocks of the files it is given and writes one JSON record per file.
# ------------------------------------------------------------------------------------------------


class _Parsed(Exception):
    """Raised once a command's argument parser accepted its command line."""


@contextlib.contextmanager
def _parse_only():
    original = argparse.ArgumentParser.parse_args

    def parse_args(self, args=None, namespace=None):
        original(self, args, namespace)
        raise _Parsed

    argparse.ArgumentParser.parse_args = parse_args
    try:
        yield
    finally:
        argparse.ArgumentParser.parse_args = original


@contextlib.contextmanager
def _process_state(argv=None):
    """Restore os.environ, sys.argv, sys.path and JAX's precision after a command (a benchmark
    script may turn float64 on at import, as its own process would)."""
    import jax

    env, old_argv, old_path = dict(os.environ), sys.argv[:], sys.path[:]
    x64 = jax.config.jax_enable_x64
    if argv is not None:
        sys.argv = argv
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(env)
        sys.argv, sys.path[:] = old_argv, old_path
        jax.config.update("jax_enable_x64", x64)


def _exit_code(fn) -> int:
    try:
        code = fn()
    except SystemExit as exc:
        code = exc.code
    return 0 if code is None else code if isinstance(code, int) else 1


def _jaxmorph(args: list[str], parse: bool) -> None:
    from jaxmorph import cli

    if parse:
        with _parse_only():
            try:
                code = _exit_code(lambda: cli.main(args))
            except _Parsed:
                return
        if code != 0:
            raise AssertionError(f"`jaxmorph {shlex.join(args)}` was refused by its parser (exit status {code})")
        if "--help" not in args and "-h" not in args:
            raise AssertionError(f"`jaxmorph {shlex.join(args)}` never parsed its arguments")
        return
    with _process_state():
        code = _exit_code(lambda: cli.main(args))
    if code != 0:
        raise AssertionError(f"`jaxmorph {shlex.join(args)}` exited with status {code}")


def _benchmark(script: str, args: list[str]) -> None:
    path = ROOT / script
    if path.parent != ROOT / "benchmarks" or not path.is_file():
        raise AssertionError(f"{script} is not a script in benchmarks/")
    with _process_state([str(path), *args]), _parse_only():
        sys.path.insert(0, str(path.parent))
        try:
            code = _exit_code(lambda: runpy.run_path(str(path), run_name="__main__"))
        except _Parsed:
            return
    if code != 0:
        raise AssertionError(f"`python {script} {shlex.join(args)}` was refused by its parser (exit status {code})")
    if "--help" not in args and "-h" not in args:
        raise AssertionError(f"`python {script}` never parsed its arguments")


def _pip(args: list[str]) -> None:
    import tomllib

    if args[:2] != ["install", "-e"] or len(args) != 3:
        raise AssertionError(f"only `pip install -e .[extras]` can be checked, got `pip {shlex.join(args)}`")
    m = re.fullmatch(r"\.(?:\[([A-Za-z0-9_,-]+)\])?", args[2])
    if m is None:
        raise AssertionError(f"`pip install -e {args[2]}` does not install this project")
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"].get("optional-dependencies", {})
    missing = [e for e in (m.group(1) or "").split(",") if e and e not in extras]
    if missing:
        raise AssertionError(f"extras {missing} are not in pyproject.toml (it has {sorted(extras)})")


def _command(argv: list[str], line: str, parse: bool) -> None:
    env = {}
    while argv and re.fullmatch(r"[A-Z_][A-Z0-9_]*=.*", argv[0]):
        key, value = argv.pop(0).split("=", 1)
        env[key] = value
    head = argv[:1]
    if head == ["jaxmorph"]:
        with _process_state():
            os.environ.update(env)
            _jaxmorph(argv[1:], parse=parse or argv[1:2] == ["reproduce"])
    elif argv[:1] == ["python"] and argv[1:2] == ["-m"] and argv[2:3] == ["pytest"]:
        if line not in ci_lines():
            raise AssertionError(f"the test command `{line}` is not the one .ci/run runs")
    elif argv[:1] == ["python"] and len(argv) > 1 and argv[1].startswith("benchmarks/"):
        with _process_state():
            os.environ.update(env)
            _benchmark(argv[1], argv[2:])
    elif head == ["pip"]:
        _pip(argv[1:])
    else:
        raise AssertionError(f"no rule checks the command `{shlex.join(argv)}`")


def _run_file(path: str) -> dict:
    namespace = {"__name__": "__main__"}
    seconds = []  # per block, for a report of where the time goes
    for lang, line, code in blocks(path):
        first = next((ln for ln in code.splitlines() if ln.strip()), "")
        seconds.append([line, time.perf_counter()])
        try:
            if lang in PYTHON:
                exec(compile(code, f"{path}:{line}", "exec"), namespace)
            elif lang in SHELL:
                for text, chain in shell_commands(code):
                    for argv in chain:
                        _command(list(argv), text, parse=False)
            else:
                raise AssertionError(f"a ```{lang} block: every block must be ```python or a shell block")
            seconds[-1][1] = round(time.perf_counter() - seconds[-1][1], 2)
        except BaseException as exc:  # noqa: BLE001  (SystemExit from a block is a failure too)
            return {"ok": False, "line": line, "first": first,
                    "error": "".join(traceback.format_exception(exc))[-6000:]}
    for line, command in inline_commands(path):
        try:
            _command(shlex.split(command), command, parse=True)
        except BaseException as exc:  # noqa: BLE001
            return {"ok": False, "line": line, "first": f"`{command}` (inline)",
                    "error": "".join(traceback.format_exception(exc))[-6000:]}
    return {"ok": True, "seconds": seconds}


def _worker(out: str, paths: list[str]) -> None:
    os.chdir(tempfile.mkdtemp(prefix="cwd-", dir=os.environ.get("HOME")))  # what the examples write
    sys.path.insert(0, str(ROOT))
    results = {}
    for path in paths:
        results[path] = _run_file(path)
        Path(out).write_text(json.dumps(results))


# ------------------------------------------------------------------------------------------------
# The tests.
# ------------------------------------------------------------------------------------------------

if __name__ != "__main__":
    import pytest

    def _group(path: str) -> tuple[str, ...]:
        """The files that run in ``path``'s worker process."""
        if path in OWN_PROCESS:
            return (path,)
        half = path in FIRST_HALF
        return tuple(p for p in DOCS if p not in OWN_PROCESS and (p in FIRST_HALF) == half)

    def _param(path: str):
        # the files of one worker process are tested by one pytest worker, which starts it once
        return pytest.param(path, marks=pytest.mark.xdist_group("docs:" + _group(path)[0]))

    _RESULTS: dict[tuple[str, ...], dict] = {}

    def _results(group: tuple[str, ...], tmp_root: Path) -> dict:
        if group not in _RESULTS:
            home = Path(tempfile.mkdtemp(prefix="home-", dir=tmp_root))
            out = home / "results.json"
            env = {**os.environ, "HOME": str(home), "XDG_CACHE_HOME": str(home / ".cache"),
                   "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
                   "MPLBACKEND": "Agg"}
            env.pop("JAXMORPH_CACHE_DIR", None)  # the examples set what they need
            env["XLA_FLAGS"] = os.environ.get("JAXMORPH_TEST_XLA_FLAGS", "")  # only the suite's (conftest.py)
            proc = subprocess.run([sys.executable, __file__, str(out), *group], env=env, cwd=ROOT,
                                  capture_output=True, text=True, timeout=600)
            done = json.loads(out.read_text()) if out.exists() else {}
            for path in group:  # a file the worker never reached: the worker itself failed
                done.setdefault(path, {"ok": False, "line": 0, "first": "(the worker process)",
                                       "error": f"exit status {proc.returncode}\n{proc.stderr[-6000:]}"})
            _RESULTS[group] = done
        return _RESULTS[group]

    @pytest.mark.parametrize("path", [_param(p) for p in DOCS])
    def test_code_blocks_run(path, tmp_path_factory):
        r = _results(_group(path), tmp_path_factory.getbasetemp())[path]
        assert r["ok"], f"{path}:{r['line']}: the block starting {r['first']!r} failed:\n{r['error']}"

    def test_every_file_has_blocks_and_only_runnable_ones():
        for path in DOCS:
            for lang, line, _ in blocks(path):
                assert lang in PYTHON + SHELL, f"{path}:{line}: a ```{lang} block is neither python nor shell"
        assert any(lang in PYTHON for lang, _, _ in blocks("README.md"))

    def test_readme_starts_with_the_two_setup_commands_and_ci_runs_the_second():
        text = (ROOT / "README.md").read_text()
        lang, line, code = blocks("README.md")[0]
        assert lang == "bash" and "\n## " not in text[: text.index("```")], "the set-up block comes first"
        commands = [ln for ln in code.splitlines() if ln.strip()]
        assert len(commands) == 2, commands
        assert commands[0].startswith("pip install -e . && jaxmorph ")
        assert commands[1] == 'pip install -e ".[dev]" && python -m pytest -q -n 2'
        assert commands[1] in ci_lines(), ".ci/run must run the README's test command verbatim"

    def test_links_and_images_resolve_and_every_page_is_linked():
        linked = set()
        for path in DOCS:
            text = FENCE.sub("", (ROOT / path).read_text())
            for target in re.findall(r"\]\(([^)\s]+)\)", text):
                if re.match(r"[a-z]+://", target) or target.startswith("#"):
                    continue
                file = (ROOT / path).parent / target.split("#")[0]
                assert file.exists(), f"{path}: the link {target!r} does not resolve"
                linked.add(file.resolve())
        for page in (ROOT / "docs").glob("*.md"):
            if page.name != "index.md":
                assert page.resolve() in linked, f"docs/{page.name} is linked from no page"
        assert (ROOT / "docs" / "index.md").resolve() in linked

    def test_a_failing_block_names_its_file_and_first_line(tmp_path):
        page = tmp_path / "page.md"
        cases = [
            ("```python\nx = 1\n```\n\n```python\nassert x == 2, 'x'\n```\n", 5, "assert x == 2, 'x'"),
            ("```bash\njaxmorph optimize --no-such-flag\n```\n", 1, "jaxmorph optimize --no-such-flag"),
            ("```bash\nmake all\n```\n", 1, "make all"),
            ("```bash\npip install -e \".[no-such-extra]\"\n```\n", 1, 'pip install -e ".[no-such-extra]"'),
            ("```text\nanything\n```\n", 1, "anything"),
            ("See `jaxmorph reproduce --quick`.\n", 1, "`jaxmorph reproduce --quick` (inline)"),
        ]
        for text, line, first in cases:
            page.write_text(text)
            r = _run_file(str(page))
            assert (r["ok"], r["line"], r["first"]) == (False, line, first), (text, r)
        page.write_text("```python\nx = 1\n```\n\n```python\nassert x == 1\n```\n")
        assert _run_file(str(page))["ok"]

    def test_readme_is_short():
        assert len((ROOT / "README.md").read_text().splitlines()) <= 200


if __name__ == "__main__":
    _worker(sys.argv[1], sys.argv[2:])
