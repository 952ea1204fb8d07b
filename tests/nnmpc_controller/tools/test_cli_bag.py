"""``nnmpc bag info``: the table of a bag written here, exactly; ``--json`` is checked on a flight's bag
(tests/nnmpc_controller/tools/ros2cli_compat/test_verbs.py)."""

from __future__ import annotations

from rclpy.serialization import serialize_message
from std_msgs.msg import String

from nnmpc_controller.bags.recorder import McapRecorder, OfferedQos, offered_qos_yaml
from nnmpc_controller.tools.cli import main


def test_the_table_gives_count_rate_and_offered_qos_per_topic(tmp_path, capsys):
    bag = tmp_path / "b.mcap"
    data = serialize_message(String(data="x"))
    unknown = OfferedQos(history="unknown", depth=0)  # what DDS discovery tells of a remote publisher
    with McapRecorder(bag, metadata={"vehicle": "paper", "plant": "builtin"}) as rec:
        rec.add_topic(
            "/a", "std_msgs/msg/String", offered_qos_yaml([OfferedQos(depth=1000, durability="transient_local")])
        )
        rec.add_topic("/bb", "std_msgs/msg/String", offered_qos_yaml([unknown, unknown]))
        for k in range(5):
            rec.write("/a", k * 250_000_000, data)
        rec.write("/bb", 1_000_000_000, data)
    assert main(["bag", "info", str(bag)]) == 0
    assert capsys.readouterr().out.splitlines() == [
        f"bag:       {bag} ({bag.stat().st_size} bytes, mcap, finished)",
        "flight:    plant=builtin vehicle=paper",
        "duration:  1.000 s (log time 0.000 s to 1.000 s)",
        "messages:  6",
        "",
        "topic  type                   count  rate [Hz]  offered QoS",
        "/a     std_msgs/msg/String        5      4.000  reliable, transient_local, keep_last 1000",
        "/bb    std_msgs/msg/String        1          -  reliable, volatile, history unknown; reliable, volatile, history unknown",
    ]
