"""mpo.plots: a figure is written whole or not at all, and the ES fitness plot reads generations.jsonl rows."""

from __future__ import annotations

import pytest

from mpo import plots

plt = plots.pyplot()
pytestmark = pytest.mark.skipif(plt is None, reason="matplotlib is not installed")


def test_a_figure_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    out = plots.save(fig, tmp_path / "a.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]

    fig, _ = plt.subplots()
    monkeypatch.setattr(fig, "savefig", lambda *a, **k: (_ for _ in ()).throw(OSError("disk full")))
    with pytest.raises(OSError, match="disk full"):
        plots.save(fig, tmp_path / "b.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]  # no b.png, no temporary file


def test_the_fitness_plot_reads_generation_rows_with_missing_values(tmp_path):
    rows = [{"generation": g, "best": 1.0 + g, "mean": 0.5, "median": None, "worst": 0.0} for g in range(3)]
    assert plots.plot_fitness(tmp_path / "f.png", rows, "toy").stat().st_size > 0
