"""``nnmpc bench scale``'s comparison of two runs' results (the pairs themselves run in the README's `make bench`)."""

from __future__ import annotations

from nnmpc_controller.analysis.bench_scale import TIMING_KEYS, format_scale_table, machine_ceiling, same_results


def test_two_results_trees_differ_only_where_a_computed_value_does() -> None:
    a = {"tracking": {"rd1": {"rmse_m": 0.07, "compute_ms": {"p50": 4.0}, "crashed": False}}, "wall_s": 10.0}
    b = {"tracking": {"rd1": {"rmse_m": 0.07, "compute_ms": {"p50": 5.5}, "crashed": False}}, "wall_s": 7.0}
    assert same_results(a, b) == []  # measured times aside
    b["tracking"]["rd1"]["rmse_m"] = 0.08
    b["tracking"]["rd1"]["extra"] = 1
    assert same_results(a, b) == ["/tracking/rd1/extra", "/tracking/rd1/rmse_m"]
    assert same_results([1.0, float("nan")], [1.0, float("nan")]) == []  # a NaN is the same NaN
    assert same_results([1, 2], [1, 2, 3]) == ["/"]
    # an entry decided by measured times (the Table 3 claim on compute time) is not a difference of results
    claim = {"claim": "Table 3", "agrees": True, "ours": "rd1 41 %", "measured": True}
    assert same_results([claim], [{**claim, "ours": "rd1 39 %", "agrees": False}]) == []
    assert same_results([{**claim, "measured": False}], [{**claim, "ours": "rd1 39 %"}]) == ["[0]/measured", "[0]/ours"]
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
    assert "no: /tracking/rd3/nmpc-node/ticks" in table and "1.72x        -" in table  # no ceiling measured
    results["pairs"]["experiment paper --quick"]["ceiling"] = {"ceiling": 1.43}
    table = format_scale_table(results)
    assert "1.72x    1.43x" in table and "ceiling: what 2 CPU-bound Python processes at once did" in table


def test_the_machine_ceiling_is_n_times_alone_over_together_per_repeat() -> None:
    """Real processes (the loop run 1 and 2 at a time): each repeat's ceiling is workers x alone / together
    of its own times, and the figures are the medians of the repeats. Its value is the machine's, not
    asserted."""
    c = machine_ceiling(2, repeats=3, loop=200_000)
    alone, together = c["repeats"]["alone_s"], c["repeats"]["together_s"]
    assert len(alone) == len(together) == len(c["ceilings"]) == 3 and min(alone + together) > 0
    assert c["ceilings"] == [2 * a / t for a, t in zip(alone, together, strict=True)]
    assert c["ceiling"] == sorted(c["ceilings"])[1]
    assert (c["alone_s"], c["together_s"]) == (sorted(alone)[1], sorted(together)[1])
