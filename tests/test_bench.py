import pytest

from tasktokens import bench
from tasktokens.cli import main


def test_bench_measures_every_column_and_writes_results(tmp_path, capsys):
    results = tmp_path / "RESULTS.md"
    results.write_text("# Benchmark results\n\nother section kept\n")
    main(["bench", "--sizes", "2", "--rounds", "1", "--seconds", "0.05", "--results", str(results)])
    table = capsys.readouterr().out
    row = [line for line in table.splitlines() if line.startswith("| 2 |")][0]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert all(float(c.rstrip("%x").replace(",", "")) > 0 for c in cells), table
    text = results.read_text()
    assert "other section kept" in text and "<!-- env_throughput:begin -->" in text
    main(["bench", "--sizes", "2", "--rounds", "1", "--seconds", "0.05", "--no-gym", "--results", str(results)])
    assert results.read_text().count("env_throughput:begin") == 1


def test_bench_refuses_bad_sizes():
    with pytest.raises(SystemExit):
        main(["bench", "--sizes", "0,16"])


def test_ratio_uses_the_faster_raw_backend():
    row = bench.Row(64, raw_batch=100.0, raw_rollout=200.0, env=150.0, made_env=140.0, gym=30.0)
    assert row.env_vs_raw == 0.75 and row.made_env_vs_raw == 0.7 and row.env_vs_gym == 5.0


def test_task_overhead_table(tmp_path, capsys):
    results = tmp_path / "RESULTS.md"
    main(["bench", "--tasks", "direction", "--sizes", "2", "--rounds", "1", "--seconds", "0.05", "--results", str(results)])
    out = capsys.readouterr().out
    assert "| upright |" in out and "| direction |" in out
    assert "task_overhead:begin" in results.read_text()
    with pytest.raises(SystemExit):
        main(["bench", "--tasks", "moonwalk"])
