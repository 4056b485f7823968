"""The quickstart notebook executes on a tiny config with no cell errors (CI keeps it fresh)."""

from __future__ import annotations

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK = Path(__file__).resolve().parents[2] / "experiments" / "quickstart.ipynb"


@pytest.fixture
def tiny_env(monkeypatch):
    """FORTE_QUICKSTART_TINY=1, and no MPLBACKEND so the kernel keeps its inline backend
    (what a user's notebook has); monkeypatch restores the environment afterwards."""
    monkeypatch.setenv("FORTE_QUICKSTART_TINY", "1")
    monkeypatch.delenv("MPLBACKEND", raising=False)


def test_committed_notebook_has_no_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "the notebook has code cells"
    assert all(not c.outputs and c.execution_count is None for c in code), \
        "commit the notebook with its outputs cleared"


@pytest.mark.slow
def test_quickstart_executes(tiny_env, tmp_path):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors, errors
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.outputs if o.output_type == "stream")
    assert "tiny budget" in text and "dJ/dλ_E" in text and "dE/dλ_E" in text
    assert "ESS per state" in text and "k = 50  diagonal" in text
    # the Σ̂ / F_n plot renders inline: run_episode switched no global backend
    plot_cells = [c for c in nb.cells if c.cell_type == "code" and "plt.show()" in c.source]
    assert plot_cells, "the notebook has its plot cell"
    for c in plot_cells:
        images = [o for o in c.outputs if o.output_type in ("display_data", "execute_result")
                  and "image/png" in o.get("data", {})]
        assert images, f"no inline image in the plot cell's outputs: {[o.output_type for o in c.outputs]}"
