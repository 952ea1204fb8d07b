"""The shipped Foxglove layout: equal to the code that builds it, naming only the topics the stack carries.

The topics are checked against :data:`~nnmpc_controller.viz.layout.TOPICS` (the table of topics and types that
both the bags and the live bridge carry). No bag is shipped under ``bags/sample/``, so the check that a freshly
recorded bag carries every one of them belongs with the flight tests (this module flies nothing).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nnmpc_controller.tools.cli import main
from nnmpc_controller.viz.layout import TOPICS, build_layout, layout_json, layout_topics

REPO = Path(__file__).resolve().parents[3]
SHIPPED = REPO / "docs" / "foxglove" / "nnmpc.json"
REGENERATE = "run `nnmpc layout --out docs/foxglove/nnmpc.json`"


def _panels(node: object) -> list[dict]:
    """Every panel of a layout document, in document order."""
    if isinstance(node, dict):
        here = [node] if node.get("type") == "panel" else []
        return here + [p for value in node.values() for p in _panels(value)]
    if isinstance(node, list):
        return [p for item in node for p in _panels(item)]
    return []


def _rotor_plot(doc: dict) -> dict:
    (plot,) = [p for p in _panels(doc) if p["panelType"] == "Plot" and "/quad/rotor_cmd" in layout_topics(p)]
    return plot


def test_the_shipped_file_is_the_generated_layout() -> None:
    text = SHIPPED.read_text(encoding="utf-8")
    json.loads(text)
    assert text == layout_json("paper"), f"docs/foxglove/nnmpc.json is out of date: {REGENERATE}"


def test_layout_json_is_the_builders_document() -> None:
    assert json.loads(layout_json("paper")) == json.loads(build_layout("paper").to_json())
    assert layout_json("paper").endswith("}\n")


def test_the_layout_names_exactly_the_carried_topics() -> None:
    named = layout_topics(json.loads(layout_json("paper")))
    assert named <= set(TOPICS), f"the layout names topics the stack does not carry: {sorted(named - set(TOPICS))}"
    missed = set(TOPICS) - {"/clock"} - named
    assert not missed, f"topics the layout never shows: {sorted(missed)}"


def test_layout_topics_reads_message_paths_and_topic_keys() -> None:
    doc = {
        "topics": {"/a/b": {"visible": True}},
        "paths": [{"value": '/c.status[0].values[:]{key=="x"}.value'}, {"value": "/d[0]"}, {"value": "/e{x==1}"}],
        "title": "not a topic",
    }
    assert layout_topics(doc) == {"/a/b", "/c", "/d", "/e"}


def test_the_scene_is_in_the_world_frame_following_the_body() -> None:
    (scene,) = [p for p in _panels(json.loads(layout_json("paper"))) if p["panelType"] == "ThreeDee"]
    assert scene["config"]["fixedFrame"] == "world"
    assert scene["config"]["followTf"] == "base_link"
    assert set(scene["config"]["topics"]) == {"/tf", "/nnmpc/scene", "/nnmpc/predicted_path"}


@pytest.mark.parametrize(
    "vehicle, low, high",
    [
        ("paper", 0.0, 9.0),  # paper.yaml: u = omega^2 in [0, 9] (rad/s)^2
        # hummingbird.yaml: omega in [0, 1500] rad/s, commanded as thrust k omega^2 with k = 5.57e-06 N/(rad/s)^2
        ("hummingbird", 5.57e-06 * 0.0**2, 5.57e-06 * 1500.0**2),
    ],
)
def test_the_rotor_plot_is_bounded_by_the_vehicles_input_limits(vehicle: str, low: float, high: float) -> None:
    plot = _rotor_plot(json.loads(layout_json(vehicle)))
    assert (plot["config"]["minYValue"], plot["config"]["maxYValue"]) == (low, high)
    assert f"[{low:g}, {high:g}]" in plot["title"]
    assert [s["value"] for s in plot["config"]["paths"]] == [f"/quad/rotor_cmd.data[{i}]" for i in range(4)]


def test_nnmpc_layout_prints_the_layout_and_writes_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["layout"]) == 0
    assert capsys.readouterr().out == layout_json("paper")
    out = tmp_path / "sub" / "hb.json"
    assert main(["layout", "--vehicle", "hummingbird", "--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == layout_json("hummingbird")


def test_nnmpc_layout_refuses_an_unknown_vehicle(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["layout", "--vehicle", "no_such_vehicle"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "no_such_vehicle" in captured.err and "unknown vehicle" in captured.err
