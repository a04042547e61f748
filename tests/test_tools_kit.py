"""tools/kit.py: the table writer, the timer and the section every benchmark writes."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools.kit import Benchmark, table, timing


def test_table_is_markdown_and_refuses_a_ragged_row() -> None:
    assert table(("a", "b"), [(1, 2.5), ("x", None)]).splitlines() == [
        "| a | b |",
        "|---|---|",
        "| 1 | 2.5 |",
        "| x | None |",
    ]
    with pytest.raises(ValueError, match="has 1 cells, the header 2"):
        table(("a", "b"), [(1,)])


def test_timing_counts_its_calls_and_orders_its_figures() -> None:
    calls = []
    t = timing(lambda: calls.append(1), samples=5, batch=3, warmup=2)
    assert len(calls) == 2 + 5 * 3 and t.samples == 5
    assert 0 <= t.low <= t.median <= t.high
    assert t.ms == pytest.approx(1e3 * t.median) and t.us == pytest.approx(1e6 * t.median)


def test_a_benchmark_writes_its_own_section_named_after_its_file(tmp_path, capsys) -> None:
    path = tmp_path / "BENCHMARKS.md"
    path.write_text("# Benchmarks\n\n<!-- begin other -->\nkept\n<!-- end other -->\n")
    bench = Benchmark("doc", str(Path(__file__).parent.parent / "tools" / "bench_demo.py"))
    bench.path = path
    bench.parser.add_argument("--n", type=int, default=1)
    assert bench.parse(["--n", "3"]).n == 3
    bench.publish(["## Demo", "", "row"])
    bench.publish("second", part="scaling")
    bench.publish("## Demo again")  # replaces, not appends
    text = path.read_text()
    assert "kept" in text and "row" not in text and "## Demo again" in text
    assert text.count("<!-- begin demo -->") == 1 and "<!-- begin demo-scaling -->" in text
    assert "Produced by `python tools/bench_demo.py --n 3`." in text
    assert "## Demo" in capsys.readouterr().out
    quiet = Benchmark("doc", str(Path(__file__).parent.parent / "tools" / "bench_demo.py"))
    quiet.path = path
    quiet.parse(["--no-write"])
    quiet.publish("not written")
    assert "not written" not in path.read_text()
