"""The benchmarks' shared formatting."""

from selvla.core.bench import markdown_table


def test_markdown_table_writes_a_header_a_rule_and_one_line_per_row():
    assert markdown_table(["a", "b"], [["1", "2"], ["3", "—"]]) == (
        "| a | b |\n|---|---|\n| 1 | 2 |\n| 3 | — |"
    )
