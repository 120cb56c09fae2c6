"""The notebooks in ``notebooks/`` run top to bottom (nbclient, in a fresh kernel).

``reproduce_paper.ipynb`` shows the output directory named by ``JAXMORPH_REPRODUCE_DIR``: here, the
quick protocol's output that ``test_reproduce.py`` makes once per session (so the protocol is not
run twice). ``differentiable_reward.ipynb`` runs with ``JAXMORPH_QUICK=1`` (a coarser plot grid).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")


NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"


def execute(name: str, tmp_path: Path):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    return outputs, text


def test_reproduce_paper_notebook_shows_the_tables_and_figures(quick_reproduce, tmp_path, monkeypatch):
    quick = quick_reproduce
    assert quick["rc"] == 0
    monkeypatch.setenv("JAXMORPH_REPRODUCE_DIR", str(quick["out"]))
    outputs, text = execute("reproduce_paper.ipynb", tmp_path)
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) == 10
    tables = "".join(o["data"].get("text/markdown", "") for o in outputs if "data" in o)
    for name in ("circle_summary_methods.csv", "combined_ellipse_hybrid_algos_L1L2R.csv",
                 "combined_rectangle_hybrid_algos_L1L2R.csv", "ground_truth.csv"):
        assert name in tables
    assert "| PPO |" in tables and "| Gradient |" in tables
    assert "wall time of the run" in text


def test_differentiable_reward_notebook_climbs_to_the_optimum(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXMORPH_QUICK", "1")
    _, text = execute("differentiable_reward.ipynb", tmp_path)
    gap = float(re.search(r"^gap: (\S+)$", text, re.M).group(1))
    assert 0 <= gap < 1e-5  # the design scored in float64, as the ground truth is
    assert re.search(r"d r_hyb / d theta2 = (-?0\.0)$", text, re.M)
