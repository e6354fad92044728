"""The committed results are outputs: the README's results table is the committed headline run's,
the results index is generated, and experiments/results/ holds no program."""

from pathlib import Path

from selfsup_grasp.pipeline.publish import headline_table, readme_block, readme_block_of, results_index

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
HEADLINE_RUN = RESULTS / "small"


def test_the_readmes_results_table_is_the_committed_headline_runs():
    """`selfsup-grasp publish runs/reproduce_small experiments/results/small --readme README.md`
    wrote it; a hand edit of either side fails here."""
    readme = (ROOT / "README.md").read_text()
    assert readme_block_of(readme) == readme_block(HEADLINE_RUN, "experiments/results/small")


def test_the_headline_run_has_every_method_in_every_table():
    header, rows = headline_table(HEADLINE_RUN)
    methods = [r for r in rows if not r[0].startswith("ceiling")]
    assert len(header) == 7 and len(methods) >= 13  # 3 drop tables + pile + packed, the decision time
    assert all(cell not in ("", "-") for row in methods for cell in row[1:])  # each measured and timed
    index = (HEADLINE_RUN / "index.md").read_text()
    assert "AVX" in index or "cores" in index  # the machine it ran on is named


def test_the_results_index_is_generated_and_short():
    text = (RESULTS / "README.md").read_text()
    assert text == results_index(RESULTS)
    assert len(text.splitlines()) <= 150


def test_the_results_hold_no_program():
    programs = [p.relative_to(RESULTS) for p in RESULTS.rglob("*") if p.suffix in (".py", ".sh")]
    assert not programs, f"programs among the results (make them package commands or steps): {programs}"
