"""``nnmpc bench scale``'s comparison of two runs' results (the pairs themselves run in the README's `make bench`)."""

from __future__ import annotations

from nnmpc_controller.analysis.bench_scale import TIMING_KEYS, format_scale_table, same_results


def test_two_results_trees_differ_only_where_a_computed_value_does() -> None:
    a = {"tracking": {"rd1": {"rmse_m": 0.07, "compute_ms": {"p50": 4.0}, "crashed": False}}, "wall_s": 10.0}
    b = {"tracking": {"rd1": {"rmse_m": 0.07, "compute_ms": {"p50": 5.5}, "crashed": False}}, "wall_s": 7.0}
    assert same_results(a, b) == []  # measured times aside
    b["tracking"]["rd1"]["rmse_m"] = 0.08
    b["tracking"]["rd1"]["extra"] = 1
    assert same_results(a, b) == ["/tracking/rd1/extra", "/tracking/rd1/rmse_m"]
    assert same_results([1.0, float("nan")], [1.0, float("nan")]) == []  # a NaN is the same NaN
    assert same_results([1, 2], [1, 2, 3]) == ["/"]
    assert {"compute_ms", "wall_s", "table3", "execution"} <= TIMING_KEYS


def test_the_table_gives_each_pair_its_times_ratio_and_sameness() -> None:
    results = {
        "machine": "m",
        "workers": 2,
        "pairs": {
            "experiment paper --quick": {
                "serial_s": 142.3,
                "parallel_s": 82.8,
                "speedup": 142.3 / 82.8,
                "engine_start_s": 5.2,
                "utilisation": 0.88,
                "differences": ["/tracking/rd3/nmpc-node/ticks"],
            }
        },
    }
    table = format_scale_table(results)
    assert "142.3" in table and "82.8" in table and "1.72x" in table and "88 %" in table
    assert "no: /tracking/rd3/nmpc-node/ticks" in table
