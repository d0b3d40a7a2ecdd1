"""Figures: heatmap labels readable and honest (colour by luminance, a crossing never reads as 1, empty cells say
why, colour bars with units), the z1 figure's legend, byte-stable output."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
import pytest

from sblf_tools.plots.runs import SavedRun, plot_lyapunov, plot_z1, plt, save_figure
from sblf_tools.plots.sweep import HATCH, cell_label, format_ratio, heatmap_figures, heatmaps, text_colour

PARAMS = [("nn.gamma", [0.01, 1.0, 10.0]), ("gains.K2_scale", [1.0, 3.0])]


def _row(gamma, k2, ratio, verdict="kept", status="completed", tau=(400.0, 2100.0, 700.0)):
    return {"params": {"nn.gamma": gamma, "gains.K2_scale": k2}, "status": status, "verdict": verdict,
            "max_ratio": ratio, "rms_z1_tail": [0.1, 0.5 * ratio, 0.2], "max_abs_tau": list(tau)}


@pytest.fixture
def rows():
    return [
        _row(0.01, 1.0, 1.0007376801171655, "crossed", "barrier"),
        _row(1.0, 1.0, 0.99996, "kept"),
        _row(10.0, 1.0, 0.2, "kept", tau=(10.0, 20.0, 30.0)),
        _row(0.01, 3.0, 0.55, "unresolved", "unresolved"),
        {"params": {"nn.gamma": 1.0, "gains.K2_scale": 3.0}, "status": "failed", "message": "boom"},
        # (10.0, 3.0): no row at all
    ]


@pytest.fixture
def figures(rows):
    figs = heatmap_figures(PARAMS, rows)
    yield figs
    for fig in figs.values():
        plt.close(fig)


def _cell_texts(fig) -> dict[tuple[int, int], matplotlib.text.Text]:
    ax = fig.axes[0]
    return {(int(round(t.get_position()[1])), int(round(t.get_position()[0]))): t for t in ax.texts}


def test_text_colour_by_luminance():
    viridis = plt.get_cmap("viridis")
    assert text_colour(viridis(1.0)) == "k"  # yellow
    assert text_colour(viridis(0.0)) == "w"  # dark purple
    assert text_colour((1.0, 1.0, 1.0, 1.0)) == "k" and text_colour((0.0, 0.0, 0.0, 1.0)) == "w"


def test_heatmap_labels_use_the_colour_of_their_background(figures):
    for fig in figures.values():
        im = fig.axes[0].images[0]
        grid = im.get_array()
        colours = set()
        for (i, j), text in _cell_texts(fig).items():
            bg = im.cmap.get_bad() if np.ma.is_masked(grid[i, j]) else im.cmap(im.norm(grid[i, j]))
            assert text.get_color() == text_colour(bg), (i, j, text.get_text())
            colours.add(text.get_color())
        assert colours == {"k", "w"}  # the grids span dark and bright cells


def test_crossing_never_reads_as_one():
    assert format_ratio(1.0007376801171655) == "1.001"
    for value in (1.0007, 1.00000004, 1.0 + 1e-15):
        assert float(format_ratio(value)) > 1.0, value
    for value in (0.99996, 1.0 - 1e-12):
        assert float(format_ratio(value)) < 1.0, value
    assert format_ratio(0.5) == "0.5" and format_ratio(1.0) == "1"
    text, marked = cell_label("max_ratio", 1.0007, "crossed")
    assert text.split("\n") == ["1.001", "crossed"] and marked
    text, marked = cell_label("max_ratio", 1.02, "kept")  # a fixed-step crossing the reference did not confirm
    assert float(text.split("\n")[0]) > 1 and "kept" in text and marked
    assert cell_label("max_ratio", 0.5, "kept") == ("0.5", False)
    assert cell_label("max_tau", 12345.6, "kept") == ("12346", False)


def test_heatmap_cells_marked_and_empty_cells_say_why(figures):
    fig = figures["max_ratio"]
    texts = {k: t.get_text() for k, t in _cell_texts(fig).items()}
    assert texts[(0, 0)] == "1.001\ncrossed"
    assert float(texts[(0, 1)]) < 1.0  # 0.99996 is printed below 1
    assert texts[(1, 0)] == "0.55\nunresolved"
    assert texts[(1, 1)] == "failed"
    assert texts[(1, 2)] == "no data"
    hatched = {(int(p.get_y() + 0.5), int(p.get_x() + 0.5)) for p in fig.axes[0].patches if p.get_hatch() == HATCH}
    assert hatched == {(0, 0), (1, 0), (1, 1)}  # crossed, unresolved, failed; kept cells and empty cells not
    assert "hatched" in fig.axes[0].get_title()
    # the same marks on the other quantities
    tau = {k: t.get_text() for k, t in _cell_texts(figures["max_tau"]).items()}
    assert tau[(0, 0)] == "2100\ncrossed" and tau[(1, 1)] == "failed" and tau[(1, 2)] == "no data"


def test_colour_bars_carry_units(figures):
    labels = {name: fig.axes[1].get_ylabel() for name, fig in figures.items()}
    assert labels["max_tau"].endswith("[N or N m]") and "tau" in labels["max_tau"]
    assert labels["rms_z1"].endswith("[m or rad]")
    assert "[-]" in labels["max_ratio"] and "1 = barrier" in labels["max_ratio"]


def _saved_run(status="barrier") -> SavedRun:
    t = np.linspace(0.0, 0.875, 36)
    nb = np.array([0.2, 1.0, 0.785])
    z1 = np.stack([0.05 * np.cos(t), -0.5 + 0.8 * t, -0.9 * nb[2] * t / t[-1]], axis=1)
    z1[-1, 2] = -1.0001 * nb[2]
    arrays = {"t": t, "z1": z1, "V1": 0.1 + t, "V2": 1.0 + t}
    record = {"law": "sblf-nn", "variant": "printed", "status": status,
              "config": {"constraints": {"Nc1": list(nb + 0.1), "A0": [0.1, 0.1, 0.1]}},
              "verdict": {"class": "crossed", "fixed_step_artefact": False}}
    return SavedRun("runs/test_run", arrays, record)


def test_z1_legend_has_barrier_and_stop_entries():
    fig = plot_z1(_saved_run())
    try:
        assert len(fig.legends) == 1 and not any(ax.get_legend() for ax in fig.axes)
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert len(labels) == len(set(labels)) == 3  # z1, barrier, stop: each once for the three panels
        assert sum(lab.startswith("barrier") and "N_{b1}" in lab for lab in labels) == 1
        stop = [lab for lab in labels if lab.startswith("run stopped")]
        assert len(stop) == 1 and "t = 0.875 s" in stop[0] and "crossed" in stop[0]
    finally:
        plt.close(fig)
    fig = plot_z1(_saved_run("completed"))  # no stop line, still the barrier entry
    try:
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert any(lab.startswith("barrier") for lab in labels) and not any("stopped" in lab for lab in labels)
    finally:
        plt.close(fig)


def test_saved_figures_are_byte_identical(tmp_path, rows):
    run = _saved_run()
    for name, make in (("z1", lambda: plot_z1(run)), ("lyapunov", lambda: plot_lyapunov(run))):
        first = save_figure(make(), str(tmp_path / f"{name}_a"))
        second = save_figure(make(), str(tmp_path / f"{name}_b"))
        for a, b in zip(first, second):
            assert Path(a).read_bytes() == Path(b).read_bytes(), (a, b)
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
    first, second = heatmaps(str(tmp_path / "a"), PARAMS, rows), heatmaps(str(tmp_path / "b"), PARAMS, rows)
    assert len(first) == 6
    for a, b in zip(first, second):
        assert Path(a).read_bytes() == Path(b).read_bytes(), (a, b)


def test_study_progress_lines(capsys):
    from sblf_tools.studies.cross_checks import _fmt_num, _say

    assert [_fmt_num(x) for x in (1e-3, 2.5e-4, 1.25e-4, 0.875, 20.0)] == ["1e-3", "2.5e-4", "1.25e-4", "0.875", "20"]
    _say(True, "dt study", 1, 10, "RK4 dt = 1e-3 s", "stopped", 0.0)
    assert capsys.readouterr().err == ""
    _say(False, "dt study", 1, 10, "RK4 dt = 1e-3 s", "RK4 stopped at the psi barrier at t = 0.875 s", 0.0)
    err = capsys.readouterr().err
    assert err.startswith("  dt study [1/10]: RK4 dt = 1e-3 s: RK4 stopped at the psi barrier at t = 0.875 s (")
    assert err.endswith(" s)\n")
