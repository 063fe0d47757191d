"""eval/pooled_table.py on the kept results (eval/results/table4_*): the pooled counts and the paired
comparisons recompute from the per-episode outcomes to the numbers the results index reports."""

import re

import pytest
from eval_kit import EVAL

RESULTS = EVAL / "results"


def pooled(capsys, *args: str) -> str:
    import pooled_table

    pooled_table.main(list(args))
    return capsys.readouterr().out


def counts(table: str) -> dict[str, str]:
    """Row label -> the pooled k/n."""
    return {row.split(" | ")[0].lstrip("| "): re.search(r"\*\*(\d+/\d+)\*\*", row).group(1)
            for row in table.splitlines() if "**" in row}


@pytest.mark.parametrize(("run", "expected"), [
    ("table4_octo", ["128/150", "46/150", "126/150", "130/150"]),
    ("table4_act_every_step", ["144/150", "54/150", "139/150", "148/150"]),
    ("table4_act_queue", ["143/150", "57/150", "137/150", "146/150"]),
])
def test_the_kept_runs_pool_to_their_reported_counts(run, expected, capsys):
    table = pooled(capsys, str(RESULTS / run))
    rows = counts(table)
    assert [rows[label] for label in ("Nominal, without the layer", "`paper` anomalies, without the layer",
                                      "`paper` anomalies, with the layer", "Nominal, with the layer")] == expected
    assert table == (RESULTS / run / "pooled_table.md").read_text()  # the committed table is this one


def test_paired_runs_compare_episode_by_episode(capsys):
    table = pooled(capsys, str(RESULTS / "table4_act_every_step"),
                   "--baseline", str(RESULTS / "table4_act_queue"))
    paired = {row.split(" | ")[0].lstrip("| "): row.split(" | ")[1:6] for row in table.splitlines()
              if row.startswith("| `")}
    # Episodes, both, only with the layer / every step, only without it / popping the queue, neither.
    assert paired["`paper_without` -> `paper_with`"] == ["150", "52", "87", "2", "9"]
    assert paired["`table4_act_queue/paper_with` -> `paper_with`"] == ["150", "130", "9", "7", "4"]
    assert paired["`table4_act_queue/nominal_with` -> `nominal_with`"] == ["150", "144", "4", "2", "0"]


def test_a_folder_without_seed_sets_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit, match="no seed_\\* folders"):
        pooled(capsys, str(tmp_path))
