"""The README's results come from the committed metrics: the block between its markers is exactly what
``cpdyn.report.readme_results`` makes of ``reports/``, so a rerun that changes a metric fails here until the README
is made again (``python -m cpdyn.report.readme_results README.md``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from cpdyn.errors import CpdynError
from cpdyn.report import readme_results

REPO = Path(__file__).resolve().parents[1]


def test_the_readmes_results_are_those_of_the_committed_metrics():
    text = (REPO / "README.md").read_text()
    assert readme_results.START in text and readme_results.END in text
    assert readme_results.render(REPO / "reports") in text, (
        "README.md's results differ from reports/: run python -m cpdyn.report.readme_results README.md"
    )


def test_a_changed_metric_changes_the_readme(tmp_path):
    reports = tmp_path / "reports"
    shutil.copytree(REPO / "reports", reports)
    path = reports / "ablation_grid.json"
    grid = json.loads(path.read_text())
    cell = next(iter(grid["grid"]))
    grid["grid"][cell]["shape"]["class_avg_acc_by_seed"][0] = 0.9876
    path.write_text(json.dumps(grid))
    assert "98.8" in readme_results.render(reports) and "98.8" not in readme_results.render(REPO / "reports")
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\n{readme_results.START}\nSTALE FIGURES\n{readme_results.END}\n\nafter\n")
    assert readme_results.main([str(readme), "--reports", str(reports)]) == 0
    text = readme.read_text()
    assert "STALE FIGURES" not in text and "98.8" in text and text.startswith("# title") and text.endswith("after\n")


def test_an_interval_of_one_value_is_said_to_show_no_spread_not_certainty():
    grid = json.loads((REPO / "reports/ablation_grid.json").read_text())
    for cells in grid["grid"].values():  # every interval with some spread: no such line
        for m in cells.values():
            m["class_avg_ci95"], m["ensemble_ci95"] = [0.1, 0.4], [0.1, 0.4]
    assert "An interval of one value" not in readme_results.grid_tables(grid)
    cell = next(iter(grid["grid"].values()))["shape"]
    cell["class_avg_ci95"], cell["ensemble_ci95"] = [0.0, 0.002], [0.5, 0.5]  # both read as one value
    text = readme_results.grid_tables(grid)
    assert "An interval of one value ([0, 0], [50, 50]) belongs to a cell whose resamples all gave" in text
    assert f"every one of the {len(grid['data']['garments'])} unseen garments" in text


def test_step_5s_claims_are_retested_in_the_readme_with_intervals_widened_for_its_garments(tmp_path):
    reports = tmp_path / "reports"
    shutil.copytree(REPO / "reports", reports)
    assert "widened for the 20" not in readme_results.render(reports)  # the committed run claims nothing in step 5
    path = reports / "metrics/verdicts.json"
    verdicts = json.loads(path.read_text())
    verdicts["motion"]["weight"]["reads_order"] = ["sequence"]  # as if step 5 had said it
    path.write_text(json.dumps(verdicts))
    garments = json.loads((reports / "continuous_summary.json").read_text())["weight"]["garments"]
    line = next(x for x in readme_results.render(reports).splitlines() if x.startswith("* With every interval"))
    assert line.startswith(f"* With every interval widened for the {garments} unseen garments (×")
    assert "the sequence classifier (GRU) reads the frames' order (weight)" in line


def test_a_readme_without_the_markers_is_refused(tmp_path):
    with pytest.raises(CpdynError, match="no results markers"):
        readme_results.replace_block("# no markers", "block", tmp_path / "README.md")


def test_the_garment_count_studys_figures_in_the_readme_and_docs_are_its_committed_metrics():
    """The README's sentence and docs/study.md's table of the garment-count study are what
    ``garment_count.run`` makes of its committed metrics (``studies/garment_count/reports/metrics/curve.json``)."""
    from cpdyn.garment_count.run import markdown_table, readme_summary

    metrics = json.loads((REPO / "studies/garment_count/reports/metrics/curve.json").read_text())
    assert readme_summary(metrics) in (REPO / "README.md").read_text()
    assert markdown_table(metrics) in (REPO / "docs/study.md").read_text()
    moved = json.loads(json.dumps(metrics))
    moved["curve"]["shape"]["continuous"]["points"][0]["mean"] = 0.987
    assert "98.7" in readme_summary(moved) and "98.7" in markdown_table(moved)
